"""The old console-script target, kept while installed ``egress`` scripts still name it.

The command line is :mod:`comparison.commands.main` (pyproject's ``egress`` entry point); an
editable install made before the move still runs ``comparison.pipeline.cli:console``. Remove this
file once every install has been refreshed (``pip install -e .``).
"""
from comparison.commands.main import console, main  # noqa: F401

__all__ = ["console", "main"]
