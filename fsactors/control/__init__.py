"""fsactors.control."""
