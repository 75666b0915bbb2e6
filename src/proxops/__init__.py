"""proxops: a batched virtual testbed for spacecraft rendezvous, proximity operations and docking."""

__version__ = "0.1.0"
