"""Engine adapters behind one Protocol, with a registry keyed by engine name."""
