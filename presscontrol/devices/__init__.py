"""CANopen devices as nodes: configuration (:mod:`.params`), start-up set-up through ``canopen``
(:mod:`.setup`), the cycle's frame map from the same PDO mapping (:mod:`.framemap`), per-node health
(:mod:`.health`), profile constants (:mod:`.profiles`) and the simulated devices (:mod:`.sim`).

None of this runs in the 1 kHz path: ``canopen`` starts a Notifier thread, so it lives in the supervisor or
in a set-up step before the RT loop; the cycle uses the struct codecs of the derived frame map.
"""
