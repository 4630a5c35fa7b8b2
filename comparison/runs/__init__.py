"""Running scenes, above the models: one scene (:mod:`.runner`), grids of scenes and their cache
(:mod:`.sweep`), where they execute (:mod:`.executors`: local processes or Dask) and a study's
pool of simulation tasks (:mod:`.tasks`)."""
