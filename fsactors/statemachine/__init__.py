"""fsactors.statemachine."""
