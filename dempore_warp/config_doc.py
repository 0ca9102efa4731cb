"""docs/config.md from the config schema: every key with its type, default, unit and allowed values.

``python -m dempore_warp.config_doc > docs/config.md`` regenerates the page;
``tests/config/test_docs_config.py`` fails when the committed page is out of step with the schema.
"""

import dataclasses
import sys

from .config import SECTIONS, Config, describe

HEADER = """# Configuration reference

Generated from the schema in `dempore_warp/config.py` by `python -m dempore_warp.config_doc > docs/config.md`;
do not edit by hand (`tests/config/test_docs_config.py` checks that this page matches the schema).

A run is one YAML file. Every value is in SI units (Pa, m, s, kg/m³, K); a string with a unit such
as `"4 MPa"` is refused. Any key can be overridden on the command line with
`--set key.path=value` (the value is read as YAML: `null`, `true`, `1e-3` and `[1, 2]` work).
A key that is not listed here, a value of the wrong type or out of range stops the run before any
work with a message naming the key, the value given and what is allowed.
"""


def _cell(text):
    """Text safe inside a Markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _default(value):
    if value is None:
        return "`null`"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, str):
        return f"`{value}`" if value else '`""`'
    return f"`{value!r}`"


def markdown():
    """The whole page, as Markdown text."""
    rows = describe()
    docs = {f.name: f.metadata.get("doc", "") for f in dataclasses.fields(Config)}
    out = [HEADER]
    top = [r for r in rows if "." not in r["key"]]
    groups = [("Top level", "", top)] + [
        (name, docs.get(name, ""), [r for r in rows if r["key"].startswith(name + ".")]) for name in SECTIONS
    ]
    for title, doc, group in groups:
        out += [f"## {'`' + title + '`' if title != 'Top level' else title}", ""]
        if doc:
            out += [doc[0].upper() + doc[1:] + ".", ""]
        out += ["| key | type | default | unit | allowed | meaning |", "|---|---|---|---|---|---|"]
        for r in group:
            out.append(
                f"| `{r['key']}` | {_cell(r['type'])} | {_cell(_default(r['default']))} | "
                f"{_cell(r['unit'])} | {_cell(r['allowed'])} | {_cell(r['doc'])} |"
            )
        out.append("")
    return "\n".join(out)


def main():
    sys.stdout.write(markdown())


if __name__ == "__main__":
    main()
