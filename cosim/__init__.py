"""Co-simulation master for the finger plant and backstepping controller FMUs (fmpy)."""
