"""Parameter sweeps: the spec (TOML), the engine (process pool or Dask) and
the case functions."""
