"""Write docs/plugins.md from the plugins' own metadata (the table `hiercorr plugins --verbose` prints).

Run: ``.venv/bin/python docs/gen_plugin_reference.py``; ``tests/test_docs.py`` fails when the
file is out of date.
"""

from __future__ import annotations

import sys
from pathlib import Path

from hiercorr.hookspecs import KINDS
from hiercorr.registry import make_registry

OUT = Path(__file__).resolve().parent / "plugins.md"


def render() -> str:
    """The reference as markdown (built-in plugins only, so the file does not depend on what
    else is installed)."""
    reg = make_registry(entry_points=False)
    lines = ["# Plugin reference", "",
             "Generated from the plugins' own metadata by `docs/gen_plugin_reference.py`;",
             "`hiercorr plugins --verbose` prints the same, including installed third-party plugins.", ""]
    for kind in reg.kinds:
        spec = KINDS[kind]
        lines += [f"## {kind} (hook `{spec.hook}`)", "",
                  f"Instances follow `hiercorr.protocols.{spec.protocol.__name__}`: `{spec.contract}`", ""]
        for name in reg.available(kind):
            info = reg.get(kind, name)
            lines += [f"### `{name}`", "", info.summary, ""]
            params = info.parameters()
            if params:
                lines += ["| parameter | default | meaning |", "|---|---|---|"]
                lines += [f"| `{p.name}` | `{p.default!r}` | {p.doc} |" for p in params]
            else:
                lines += ["No parameters."]
            lines += [""]
    return "\n".join(lines)


def main() -> int:
    OUT.write_text(render())
    sys.stdout.write(f"wrote {OUT}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
