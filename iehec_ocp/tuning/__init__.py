"""PI tuning of the IEHEC velocity loop: design methods (MIGO, phase margin,
SIMC), tuning runs over an operating grid and their verification."""
