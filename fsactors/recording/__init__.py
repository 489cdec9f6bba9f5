"""fsactors.recording: a run's topics to MCAP (Foxglove schemas and a raw channel), and replay."""
