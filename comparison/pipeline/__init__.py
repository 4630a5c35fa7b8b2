"""The base of the run machinery, below the models: the scene schema and validation
(:mod:`.scene`), the progress protocol (:mod:`.progress`), the results store with its atomic
writes (:mod:`.store`) and report sections (:mod:`.report`). Running scenes is
:mod:`comparison.runs`; the command line is :mod:`comparison.commands`."""
