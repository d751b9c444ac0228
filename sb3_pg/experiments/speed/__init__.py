"""Speed measurements: where an iteration's time goes (:mod:`.phases`), at the default entries (:mod:`.entries`)."""
