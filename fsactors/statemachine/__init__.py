"""fsactors.statemachine: the AS state machine (FS T14.8 / ADS-DV VCU) as a pure core."""

from fsactors.statemachine.as_machine import AsInputs, AsStateMachine

__all__ = ["AsInputs", "AsStateMachine"]
