"""Analyses of records and runs: the numbers a report section states, computed from event and
shell tables (flow rates, the Beverloo law, clogging statistics, ...). No simulation runs here: the
studies run the models and hand these their tables."""
