"""Regenerate README's images, ``docs/img/fig1.png`` and ``docs/img/fig2.png``, from the current code.

::

    python3 docs/make_images.py      # about 1-2 minutes on 2 cores (the continuum and shell studies)

Each image is a figure of ``egress reproduce --scale quick --seed 2006 --only continuum --only shell``
(``fig1_continuum.png`` and ``fig2.png``), copied unchanged apart from a PNG text chunk that names this
script, the command, the egress version and the date. The script prints the numbers README quotes
beside the images (the mean avalanche size at r0 = 5 dr), so the text can be checked against them.
"""
from __future__ import annotations

import json
import sys
import tempfile
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this tree's packages, not an installed copy

from comparison.pipeline.progress import Progress  # noqa: E402
from comparison.commands.reproduce import reproduce  # noqa: E402
from comparison.pipeline.store import atomic_path, package_version  # noqa: E402

COMMAND = "egress reproduce --scale quick --seed 2006 --only continuum --only shell"
IMAGES = {"fig1.png": "fig1_continuum.png", "fig2.png": "fig2.png"}


def main() -> int:
    from PIL import Image, PngImagePlugin

    with tempfile.TemporaryDirectory() as tmp:
        with Progress("docs/img") as progress:
            summary = reproduce(Path(tmp) / "out", scale="quick", seed=2006, only=["continuum", "shell"],
                                progress=progress)
        made = datetime.now(timezone.utc).isoformat(timespec="seconds")
        for name, source in IMAGES.items():
            info = PngImagePlugin.PngInfo()
            info.add_text("Source", f"docs/make_images.py: {source} of `{COMMAND}`")
            info.add_text("Software", f"egress {package_version()}")
            info.add_text("Creation Time", made)
            with Image.open(Path(tmp) / "out" / source) as im, atomic_path(ROOT / "docs" / "img" / name) as dst:
                im.save(dst, format="PNG", pnginfo=info)
    shell = summary["studies"].get("shell", {})
    quoted = {k: v for k, v in shell.items() if not isinstance(v, (dict, list))}
    print(json.dumps({"images": [f"docs/img/{n}" for n in IMAGES], "command": COMMAND, "shell": quoted}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
