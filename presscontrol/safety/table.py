"""The fault table: each fault's reaction, ``controlled_stop`` or ``safe``, with rule 4 enforced when it is built."""

from __future__ import annotations

from presscontrol.errors import ConfigError
from presscontrol.safety.faults import CONTROLLED_STOP, FEEDBACK_FAULTS, REACTION_KEYS, SAFE


class FaultTable:
    """Reactions per fault bit, from a :class:`~presscontrol.safety.params.SafetyParams`.

    ``hold_mask``: the bits that react ``controlled_stop`` (brought to rest in closed loop, then held); every other bit,
    the loop's own included, reacts ``safe`` (valve null + holding valve closed). A feedback fault (transducer
    faults, frozen readings, FEEDBACK_LOST, MEASUREMENT_INVALID) asked to react ``controlled_stop`` is refused with a
    ConfigError naming the key (``safety.<key>``), as the config loader does through ``SafetyParams.check``.
    Several faults at once: ``safe`` wins (``reaction(bits)``).
    """

    __slots__ = ("hold_mask", "reactions")

    def __init__(self, params=None, key_prefix: str = "safety."):
        if params is None:
            from presscontrol.safety.params import SafetyParams

            params = SafetyParams()
        from presscontrol.safety.params import reaction_problems

        problems = reaction_problems(params)
        if problems:
            raise ConfigError([(key_prefix + k, v, e) for k, v, e in problems])
        hold = 0
        reactions = {}
        for key, bit in REACTION_KEYS.items():
            r = getattr(params, key)
            reactions[bit] = r
            if r == CONTROLLED_STOP:
                hold |= bit
        self.hold_mask = hold & ~FEEDBACK_FAULTS
        self.reactions = reactions

    def reaction(self, bits: int) -> str:
        """The reaction to the set ``bits``: ``controlled_stop`` only when every one of them reacts so."""
        bits = int(bits)
        if bits and not (bits & ~self.hold_mask):
            return CONTROLLED_STOP
        return SAFE

    def forcing(self, bits: int) -> int:
        """The bits among ``bits`` that force valve null + holding valve closed."""
        return int(bits) & ~self.hold_mask


__all__ = ["FaultTable"]
