"""Bundled robot, sensor and pipeline profiles (TOML), found by name."""
