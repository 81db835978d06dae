"""Source-to-source rewriting of a harness script and its bundled modules for the Robotarium.

The rewrite edits only import statements and the names they bind (so comments, layout and every
other line stay as written):

* ``harness.robotarium`` and ``harness.utilities.*`` become ``rps.robotarium`` and
  ``rps.utilities.*`` (the harness mirrors the rps module layout);
* a bundled package module (``formation.safety.filter``) becomes its flat file
  (``formation_safety_filter``), relative imports included, because a submission is a flat set of
  files;
* for the V2 target, V1 utility names are replaced by their V2 names, ``call_at_scripts_end()`` by
  ``debug()``, positional ``Robotarium(...)`` arguments by keywords and ``r.axes``/``r.figure`` by
  ``r._axes_handle``/``r._fig``.

Edits are computed from ``ast`` node positions (UTF-8 byte columns) and applied to the bytes.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from formation.errors import ExportError

__all__ = [
    "RPS_MODULES",
    "V1_ROBOTARIUM_ARGS",
    "V2_DROPPED_KEYWORDS",
    "ModuleMap",
    "V2Renames",
    "flat_name",
    "rewrite",
]

#: Harness modules with an rps counterpart (same names, same layout).
RPS_MODULES = {
    "harness.robotarium": "rps.robotarium",
    "harness.utilities": "rps.utilities",
    "harness.utilities.transformations": "rps.utilities.transformations",
    "harness.utilities.barrier_certificates": "rps.utilities.barrier_certificates",
    "harness.utilities.controllers": "rps.utilities.controllers",
    "harness.utilities.graph": "rps.utilities.graph",
    "harness.utilities.misc": "rps.utilities.misc",
}

#: V1 ``Robotarium`` positional parameter order (robotarium-api.md §1.2).
V1_ROBOTARIUM_ARGS = ("number_of_robots", "show_figure", "sim_in_real_time", "initial_conditions")

#: Keywords a V1 utility accepts and its V2 counterpart does not (robotarium-api.md §2.1):
#: V2's ``create_si_to_uni_mapping`` has no ω clip; V2's ``step()`` thresholds the wheels.
V2_DROPPED_KEYWORDS = {"create_si_to_uni_mapping": ("angular_velocity_limit",)}


def flat_name(module: str) -> str:
    """File stem of a bundled module in the flat export: ``a.b`` -> ``a_b``."""
    return module.replace(".", "_")


@dataclass
class ModuleMap:
    """Where each imported module lives in the export.

    Attributes
    ----------
    bundled : set of str
        Dotted names of the project modules copied into the export (flattened).
    bundled_packages : tuple of str
        Top-level packages whose modules may be bundled (``formation``, ``robot_models``).
    """

    bundled: set[str] = field(default_factory=set)
    bundled_packages: tuple[str, ...] = ("formation", "robot_models")
    resolver: Callable[[str], object] | None = None

    def is_module(self, module: str) -> bool:
        """Whether dotted ``module`` is a module (not an attribute of its parent)."""
        if module in RPS_MODULES or module in self.bundled:
            return True
        return self.resolver is not None and self.resolver(module) is not None

    def target(self, module: str) -> str | None:
        """Export-side module name of ``module`` or ``None`` if it is not rewritten."""
        if module in RPS_MODULES:
            return RPS_MODULES[module]
        if module.split(".")[0] in self.bundled_packages:
            return flat_name(module)
        return None

    def is_project(self, module: str) -> bool:
        top = module.split(".")[0]
        return top in ("harness", "experiments", "analysis", "benchmarks", *self.bundled_packages)


@dataclass(frozen=True)
class V2Renames:
    """V1 -> V2 renames of the rps utilities (from ``harness/utilities/v2_names.json``).

    Attributes
    ----------
    names : mapping
        ``rps`` module (``"rps.utilities.barrier_certificates"``) -> {V1 name: V2 name}; a V2 name
        of ``None`` means the V1 name has no drop-in V2 equivalent (removed or different
        semantics) and the export is refused.
    notes : mapping
        V1 name -> why it has no drop-in equivalent (used in the refusal message).
    attributes : mapping
        ``Robotarium`` instance attribute -> V2 name (``None``: refused).
    """

    names: Mapping[str, Mapping[str, str | None]]
    notes: Mapping[str, str] = field(default_factory=dict)
    attributes: Mapping[str, str | None] = field(default_factory=dict)
    #: ``rps`` module -> {V1 name: export file (stem) that provides it for V2}: imported by name,
    #: these V1 helpers come from that file of the export instead of being refused.
    helpers: Mapping[str, Mapping[str, str]] = field(default_factory=dict)

    def helper(self, module: str, name: str) -> str | None:
        """The export file (stem) that provides V1 ``module.name`` on V2, or ``None``."""
        return self.helpers.get(module, {}).get(name)

    def attribute(self, name: str) -> str:
        """V2 name of Robotarium instance attribute ``name`` (refuses removed ones)."""
        if name in self.attributes:
            v2 = self.attributes[name]
            if v2 is None:
                note = self.notes.get(name, "it changed in V2")
                raise ExportError(
                    f"cannot export to the V2 API: Robotarium attribute '{name}' has no drop-in "
                    f"V2 equivalent ({note})"
                )
            return v2
        return name

    def lookup(self, module: str, name: str) -> str | None:
        table = self.names.get(module, {})
        if name in table:
            v2 = table[name]
            if v2 is None:
                note = self.notes.get(name, "it was removed or changed meaning in V2")
                raise ExportError(
                    f"cannot export to the V2 API: {module}.{name} has no drop-in V2 "
                    f"equivalent ({note})"
                )
            return v2
        return name


def _line_offsets(data: bytes) -> list[int]:
    offsets = [0]
    for i, b in enumerate(data):
        if b == 0x0A:
            offsets.append(i + 1)
    return offsets


def _dotted(node: ast.AST) -> list[ast.AST] | None:
    """The chain ``[Name, Attribute, Attribute, ...]`` of a pure dotted expression, else None."""
    chain = []
    while isinstance(node, ast.Attribute):
        chain.append(node)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    chain.append(node)
    chain.reverse()
    return chain


def _chain_text(chain: list[ast.AST]) -> list[str]:
    return [chain[0].id] + [n.attr for n in chain[1:]]  # type: ignore[attr-defined]


class _Rewriter:
    def __init__(
        self,
        source: str,
        file: str,
        modules: ModuleMap,
        package: str | None,
        v2: V2Renames | None,
        notes: list[str] | None,
    ) -> None:
        self.notes = notes if notes is not None else []
        self.file = file
        self.data = source.encode("utf-8")
        self.lines = _line_offsets(self.data)
        self.modules = modules
        self.package = package
        self.v2 = v2
        self.edits: list[tuple[int, int, str]] = []
        self.bound_modules: dict[str, str] = {}  # local alias -> export module
        self.bare_prefixes: dict[str, str] = {}  # "harness.robotarium" -> "rps.robotarium"
        self.renamed_names: dict[str, str] = {}  # V2: local V1 name -> V2 name
        self.robotarium_vars: set[str] = set()

    # ------------------------------------------------------------------ helpers
    def _off(self, lineno: int, col: int) -> int:
        return self.lines[lineno - 1] + col

    def _span(self, node: ast.AST) -> tuple[int, int]:
        return (
            self._off(node.lineno, node.col_offset),  # type: ignore[attr-defined]
            self._off(node.end_lineno, node.end_col_offset),  # type: ignore[attr-defined]
        )

    def _edit(self, node: ast.AST, text: str) -> None:
        a, b = self._span(node)
        self.edits.append((a, b, text))

    def _fail(self, node: ast.AST, message: str) -> ExportError:
        return ExportError(f"{self.file}:{node.lineno}: {message}")  # type: ignore[attr-defined]

    def _absolute(self, node: ast.ImportFrom) -> str:
        if node.level == 0:
            return node.module or ""
        if self.package is None:
            raise self._fail(node, "relative import outside a package cannot be exported")
        parts = self.package.split(".")
        if node.level - 1 > len(parts) - 1:
            raise self._fail(node, "relative import goes above the top-level package")
        base = parts[: len(parts) - (node.level - 1)]
        if node.module:
            base.append(node.module)
        return ".".join(base)

    def _map(self, node: ast.AST, module: str) -> str | None:
        target = self.modules.target(module)
        if target is None and self.modules.is_project(module):
            allowed = ", ".join(sorted(RPS_MODULES))
            raise self._fail(
                node,
                f"import of '{module}' cannot be exported: a Robotarium script may use from "
                f"this project only {allowed} (as rps) and the "
                f"{'/'.join(self.modules.bundled_packages)} packages (copied in)",
            )
        if target is not None and module.split(".")[0] in self.modules.bundled_packages:
            self.modules.bundled.add(module)
        return target

    def _v2_name(self, module: str, name: str) -> str:
        if self.v2 is None or not module.startswith("rps."):
            return name
        return self.v2.lookup(module, name)

    # ------------------------------------------------------------------ imports
    def visit_import(self, node: ast.Import) -> None:
        parts: list[str] = []
        changed = False
        for alias in node.names:
            target = self._map(node, alias.name)
            if target is None:
                parts.append(alias.name + (f" as {alias.asname}" if alias.asname else ""))
                continue
            changed = True
            if alias.asname:
                parts.append(f"{target} as {alias.asname}")
                self.bound_modules[alias.asname] = target
            elif target.split(".")[0] == alias.name.split(".")[0] and "." not in target:
                parts.append(target)
            else:
                # `import a.b.c` binds `a` and makes a.b, a.b.c reachable: the flat export
                # imports each bundled prefix module and code using the dotted path is renamed
                src_parts = alias.name.split(".")
                for k in range(1, len(src_parts) + 1):
                    prefix = ".".join(src_parts[:k])
                    t = self.modules.target(prefix)
                    if t is None:
                        continue
                    self.bare_prefixes[prefix] = t
                    bundled = prefix.split(".")[0] in self.modules.bundled_packages
                    if bundled and k < len(src_parts) and self.modules.is_module(prefix):
                        self._map(node, prefix)
                        if t not in parts:
                            parts.append(t)
                parts.append(target)
        if changed:
            self._edit(node, "import " + ", ".join(parts))

    def visit_importfrom(self, node: ast.ImportFrom) -> None:
        module = self._absolute(node)
        if module == "harness":
            subs = [f"harness.{a.name}" for a in node.names]
            bad = [m for m in subs if m not in RPS_MODULES]
            if bad:
                self._map(node, bad[0])  # raises the refusal
            self._edit(
                node,
                "; ".join(
                    f"import {RPS_MODULES[m]} as {a.asname or a.name}"
                    for m, a in zip(subs, node.names)
                ),
            )
            for m, a in zip(subs, node.names):
                self.bound_modules[a.asname or a.name] = RPS_MODULES[m]
            return
        target = self._map(node, module)
        if target is None:
            if node.level:
                raise self._fail(node, f"relative import of '{module}' cannot be exported")
            return
        statements: list[str] = []
        kept: list[str] = []
        for alias in node.names:
            sub = f"{module}.{alias.name}"
            sub_target = self.modules.target(sub) if alias.name != "*" else None
            is_submodule = sub_target is not None and self.modules.is_module(sub)
            if is_submodule:
                self._map(node, sub)
                local = alias.asname or alias.name
                statements.append(f"import {sub_target} as {local}")
                self.bound_modules[local] = sub_target
                continue
            helper = self.v2.helper(target, alias.name) if self.v2 is not None else None
            if helper is not None:
                local = alias.asname or alias.name
                as_text = f" as {local}" if local != alias.name else ""
                statements.append(f"from {helper} import {alias.name}{as_text}")
                continue
            new = self._v2_name(target, alias.name) if alias.name != "*" else "*"
            if alias.asname:
                kept.append(f"{new} as {alias.asname}")
            else:
                kept.append(new)
                if new != alias.name:
                    self.renamed_names[alias.name] = new
        if kept:
            statements.insert(0, f"from {target} import " + ", ".join(kept))
        self._edit(node, "; ".join(statements))

    # ------------------------------------------------------------------ uses
    def visit_chain(self, node: ast.Attribute, chain: list[ast.AST]) -> bool:
        names = _chain_text(chain)
        # dotted module path bound by "import a.b.c"
        for k in range(len(names), 0, -1):
            prefix = ".".join(names[:k])
            if prefix in self.bare_prefixes:
                target = self.bare_prefixes[prefix]
                if k < len(names) and self.v2 is not None:
                    v2 = self._v2_name(target, names[k])
                    if v2 != names[k]:
                        self._edit(chain[k], f"{target}.{v2}")
                        return True
                if target != prefix:
                    self._edit(chain[k - 1], target)
                return True
        base = names[0]
        if base in self.bound_modules and len(names) > 1 and self.v2 is not None:
            target = self.bound_modules[base]
            v2 = self._v2_name(target, names[1])
            if v2 != names[1]:
                self._edit(chain[1], f"{base}.{v2}")
            return True
        if self.v2 is not None and base in self.robotarium_vars and len(names) >= 2:
            new = self.v2.attribute(names[1])
            if new != names[1]:
                self._edit(chain[1], f"{base}.{new}")
                return True
        return False

    def visit_call_v2(self, node: ast.Call) -> None:
        func = node.func
        if isinstance(func, ast.Attribute) and func.attr == "call_at_scripts_end":
            if node.args or node.keywords:
                raise self._fail(node, "call_at_scripts_end() takes no arguments")
            a, _ = self._span(func.value)
            _, b = self._span(node)
            value_src = self.data[a : self._span(func.value)[1]].decode("utf-8")
            self.edits.append((a, b, f"{value_src}.debug()"))
            return
        callee = _dotted(func)
        if callee is None:
            return
        fname = _chain_text(callee)[-1]
        if fname in V2_DROPPED_KEYWORDS:
            self._drop_keywords(node, fname)
            return
        if fname != "Robotarium" or not node.args:
            return
        if len(node.args) > len(V1_ROBOTARIUM_ARGS) or any(
            isinstance(a, ast.Starred) for a in node.args
        ):
            raise self._fail(node, "cannot map this positional Robotarium(...) call to V2 keywords")
        start, _ = self._span(node.args[0])
        _, end = self._span(node.args[-1])
        pieces = []
        for name, arg in zip(V1_ROBOTARIUM_ARGS, node.args):
            a, b = self._span(arg)
            pieces.append(f"{name}={self.data[a:b].decode('utf-8')}")
        self.edits.append((start, end, ", ".join(pieces)))

    def _drop_keywords(self, node: ast.Call, fname: str) -> None:
        drop = V2_DROPPED_KEYWORDS[fname]
        gone = [kw for kw in node.keywords if kw.arg in drop]
        if not gone:
            return
        args = [*node.args, *node.keywords]
        start, _ = self._span(args[0])
        _, end = self._span(args[-1])
        kept = []
        for a in args:
            if a in gone:
                continue
            i, j = self._span(a)
            kept.append(self.data[i:j].decode("utf-8"))
        self.edits.append((start, end, ", ".join(kept)))
        names = ", ".join(kw.arg for kw in gone)  # type: ignore[misc]
        self.notes.append(
            f"{self.file}:{node.lineno}: V2 {fname}() has no {names} argument; dropped (V2 "
            "thresholds the wheel speeds in step() instead)"
        )

    @staticmethod
    def _makes_robotarium(value: ast.expr) -> bool:
        """``r = Robotarium(...)``, ``r = hooks.make_robotarium(...)`` or a conditional of them."""
        for sub in ast.walk(value):
            if isinstance(sub, ast.Call):
                callee = _dotted(sub.func)
                if callee is not None and _chain_text(callee)[-1] in (
                    "Robotarium",
                    "make_robotarium",
                ):
                    return True
        return False

    def run(self, tree: ast.Module) -> str:
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                self.visit_import(node)
            elif isinstance(node, ast.ImportFrom):
                self.visit_importfrom(node)
            elif isinstance(node, ast.Assign) and self._makes_robotarium(node.value):
                for t in node.targets:
                    if isinstance(t, ast.Name):
                        self.robotarium_vars.add(t.id)
        skip: set[int] = set()
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Attribute):
                chain = _dotted(node)
                if chain is not None:
                    for n in chain:
                        skip.add(id(n))
                    self.visit_chain(node, chain)
                    continue
            if isinstance(node, ast.Name) and node.id in self.renamed_names:
                self._edit(node, self.renamed_names[node.id])
        if self.v2 is not None:
            for node in ast.walk(tree):
                if isinstance(node, ast.Call):
                    self.visit_call_v2(node)
        return self._apply()

    def _apply(self) -> str:
        edits = sorted(self.edits)
        out = bytearray()
        pos = 0
        for a, b, text in edits:
            if a < pos:
                # nested edit inside an already rewritten span: the outer one wins only if it
                # contains this one entirely and was produced from source text (calls)
                raise ExportError(f"{self.file}: overlapping rewrites at byte {a} (internal)")
            out += self.data[pos:a]
            out += text.encode("utf-8")
            pos = b
        out += self.data[pos:]
        return out.decode("utf-8")


def rewrite(
    source: str,
    file: str,
    modules: ModuleMap,
    *,
    package: str | None = None,
    v2: V2Renames | None = None,
    notes: list[str] | None = None,
) -> str:
    """Rewrite one file's imports (and, for V2, its V1 names) for the flat Robotarium export.

    Parameters
    ----------
    source : str
        Python source of the script or of a bundled module.
    file : str
        Name used in error messages.
    modules : ModuleMap
        Module mapping; bundled modules met here are added to ``modules.bundled``.
    package : str, optional
        The package the file belongs to (for relative imports), e.g. ``"formation.safety"``.
    v2 : V2Renames, optional
        Apply the V2 renames (V2 target); ``None`` for V1.
    notes : list, optional
        Receives one line per behaviour-relevant V2 change (e.g. a dropped keyword).

    Returns
    -------
    str
        The rewritten source.
    """
    try:
        tree = ast.parse(source, filename=file)
    except SyntaxError as exc:
        raise ExportError(f"{file}:{exc.lineno}: cannot parse: {exc.msg}") from None
    return _Rewriter(source, file, modules, package, v2, notes).run(tree)
