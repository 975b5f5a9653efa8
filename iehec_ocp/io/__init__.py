"""Input and output files: model files (TOML), schedules (CSV), specs, and the
atomic writers every output goes through."""
