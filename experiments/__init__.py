"""The paper's experiments as Robotarium-style scripts with YAML configs, under versioned ids."""
