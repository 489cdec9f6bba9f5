"""fsactors: a Formula Student Driverless autonomous system as a dataflow of Ray actors."""

__version__ = "0.1.0"
