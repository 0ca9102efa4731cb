"""docs/config.md is the schema's own listing: regenerated, it is the committed page."""

from pathlib import Path

from dempore_warp.config import describe
from dempore_warp.config_doc import markdown

PAGE = Path(__file__).resolve().parents[2] / "docs" / "config.md"


def test_config_page_matches_the_schema():
    assert PAGE.read_text(encoding="utf-8") == markdown(), (
        "docs/config.md is out of step with the config schema; regenerate it with "
        "`python -m dempore_warp.config_doc > docs/config.md`"
    )


def test_config_page_lists_every_key_once():
    text = PAGE.read_text(encoding="utf-8")
    for row in describe():
        assert text.count(f"| `{row['key']}` |") == 1, row["key"]
