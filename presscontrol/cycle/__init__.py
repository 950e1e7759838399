"""Press cycles: recipes (:mod:`.recipe`), the per-cycle step sequencer (:mod:`.sequencer`), the pipeline that
runs it (:mod:`.pipeline`), the evaluation of a part's force-displacement curve (:mod:`.evaluate`) and the
per-part results database (:mod:`.store`). docs/cycle.md describes all of it."""
