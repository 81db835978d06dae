"""The paper's method: the uncoupled double-integrator formation controller and its CBF filter.

Depends on numpy and scipy only (and a QP solver in ``formation.safety``); it never imports
``harness`` or ``pymunk`` because exports copy it next to a testbed script.
"""
