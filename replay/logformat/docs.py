"""The JSON topics' field tables, generated from their specs for docs/mcap-topics.md.

The page carries :func:`topics_markdown` verbatim (tests/test_replay_logformat.py checks it),
so it cannot drift from the code. After changing a spec, print the tables and replace the
page's ``### `/...` `` sections with them::

    python -c "from replay.logformat import topics_markdown as t; print(t(), end='')"
"""

from __future__ import annotations

from collections.abc import Iterable

from replay.logformat.topics import JSON_TOPICS, JsonTopic


def topics_markdown(specs: Iterable[JsonTopic] = JSON_TOPICS.values()) -> str:
    """One ``###`` section per topic: its doc, then a field | type | unit | meaning table."""
    blocks = []
    for spec in specs:
        lines = [
            f"### `{spec.topic}` (`{spec.schema_name}`)",
            "",
            spec.doc,
            "",
            "| field | type | unit | meaning |",
            "|---|---|---|---|",
        ]
        for f in spec.fields:
            kind = f.kind + (f" ({' / '.join(f.enum)})" if f.enum else "")
            lines.append(f"| `{f.name}` | {kind} | {f.unit} | {f.doc} |")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks) + "\n"
