"""Applications on top of the library: the circuit comparison, parameter
sweeps, the report, figures and the command-line interface."""
