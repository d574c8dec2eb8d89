"""The MJX environment: design bank, config, reward terms and the quadruped env."""
