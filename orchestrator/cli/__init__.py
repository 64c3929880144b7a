"""The command line: `ringmpc ...` (parsing and the command functions; no simulation here)."""
