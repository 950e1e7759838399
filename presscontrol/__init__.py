"""presscontrol: motion control of the electro-hydraulic axis of a hydraulic press."""

__version__ = "0.1.0"
