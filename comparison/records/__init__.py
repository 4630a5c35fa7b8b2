"""Records: what was observed (positions or escape events), where (the room's geometry) and in
which units, whatever produced it. The shipped datasets (:mod:`.datasets`), the exporters to
PedPy / JuPedSim files (:mod:`.export`) and the shipped rooms as crowd scenes (:mod:`.replay`)."""
