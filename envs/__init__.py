"""cvtgym environments. ``envs.physics`` is the numpy-only powertrain core."""
