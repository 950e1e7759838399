"""Safety monitors (window + delay, freshness, plausibility, frozen value, latch) and the fault table.

Pure functions of numbers (ARCHITECTURE rule 1): :mod:`.monitors` (the small monitors), :mod:`.faults`
(bits and names), :mod:`.table` (reactions), :mod:`.params` (the ``safety:`` section), :mod:`.monitor`
(:class:`SafetyMonitor`, the declared RtLoop monitor that composes them; :class:`FunctionMonitor`).
"""

from presscontrol.safety.faults import FEEDBACK_FAULTS, SAFETY_FAULT_NAMES  # noqa: F401
