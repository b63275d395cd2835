"""swq-gym."""
