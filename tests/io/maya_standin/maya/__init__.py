# A recording stand-in for Maya's Python package, for tests only (see cmds.py).
