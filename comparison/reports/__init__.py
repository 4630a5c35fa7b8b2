"""The report sections' text: Markdown renderers that turn a study's tables and fits into its
section of report.md (and its summary numbers). No simulation and no fitting here."""
