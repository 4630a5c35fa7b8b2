"""Records: what was observed (positions or escape events), where (the room's geometry) and in
which units, whatever produced it (docs/records.md). The Record and its adapters
(:mod:`.record`), the shipped datasets (:mod:`.datasets`), the loaders of a user's trajectory
files (:mod:`.loaders`), the exporters to PedPy / JuPedSim files (:mod:`.export`) and the
shipped rooms as crowd scenes (:mod:`.replay`)."""
