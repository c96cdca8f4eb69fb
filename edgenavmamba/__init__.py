"""EdgeNavMamba: Mamba object detection and box-state PPO navigation for edge robots."""

__version__ = "0.1.0"
