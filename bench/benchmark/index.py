"""``index.md``: one page linking every table, precision-recall plot and gallery of a run."""

from __future__ import annotations

from pathlib import Path

from .cache import atomic_write_text

__all__ = ["write_index"]


def write_index(out: Path, entries: list, extra: list, meta: dict) -> Path:
    """``entries``: ``[(data set label, protocol, subfolder, {title: relative path}, summary line)]``.

    Only files that exist are linked (a figure skipped is said so, not linked).
    """
    out = Path(out)
    lines = ["# canonforms benchmark", ""]
    lines += [f"- {k}: {v}" for k, v in meta.items()] + [""]
    for label, protocol, sub, files, summary in entries:
        lines += [f"## {label}, protocol {protocol}", "", summary, ""]
        for title, rel in files.items():
            p = Path(sub) / rel
            if (out / p).is_file():
                lines.append(f"- [{title}]({p.as_posix()})")
        lines.append("")
    lines += extra
    lines += ["Log (progress, every failure with its traceback): [log.txt](log.txt)", ""]
    return atomic_write_text(out / "index.md", "\n".join(lines))
