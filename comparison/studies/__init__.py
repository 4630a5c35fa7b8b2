"""Studies: each module has ``reproduce(out_dir, *, scale, seed, progress) -> ReportSection``.

They are listed, in report order, in :data:`comparison.commands.reproduce.STUDIES`.
"""
