"""``egress replay`` (issue 27): a slot, not registered yet.

A replay drives the crowd model with a record's room, entries and exit line
(:mod:`comparison.records.replay`); the command that does it for any trajectory file goes here,
with ``add_subparser(sub)`` and ``run_command(args)`` like its neighbours, and one entry in
:data:`comparison.commands.main.SUBCOMMANDS`.
"""
from __future__ import annotations

__all__: list[str] = []

#: the commands this module registers, with their one-line help (none yet)
HELP: dict[str, str] = {}


def add_subparser(sub) -> None:
    """Registers nothing yet: ``egress replay`` is issue 27's."""
