"""The generated reference pages (docs/cli.md, docs/scenarios.md) equal what their generators
write, and list what the code defines."""

from __future__ import annotations

import pytest

from detc import pages
from scenarios import robots


@pytest.mark.parametrize("rel", sorted(pages.PAGES))
def test_the_committed_page_equals_what_its_generator_writes(rel):
    committed = (pages.ROOT / rel).read_text()
    assert committed == pages.PAGES[rel](), f"{rel} is stale: run python -m detc.pages"


def test_scenarios_page_lists_every_key_with_the_readers_default():
    text = pages.scenarios_page()
    for sec in robots.SECTIONS:
        for key in sec.keys:
            assert f"| `{key.name}` | {pages._cell(key.default)} |" in text, (sec.name, key)
    # a default read from a configuration class shows that class's value
    assert "| `sim_dt` | `0.002` | s |" in text and "| `xi` | `2.0` | 1/s |" in text


def test_cli_page_lists_every_subcommand_and_option():
    from detc.cli import build_parser

    text = pages.cli_page()
    sub = next(a for a in build_parser()._actions if hasattr(a, "choices") and a.choices
               and isinstance(a.choices, dict))
    for name, parser in sub.choices.items():
        assert f"## `detc {name}`" in text
        for act in parser._actions:
            for opt in act.option_strings:
                if opt not in ("-h", "--help"):
                    assert f"`{opt}`" in text, (name, opt)


def test_check_mode_reports_a_stale_page(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(pages, "ROOT", tmp_path)
    (tmp_path / "docs").mkdir()
    assert pages.main(["--check"]) == 1
    assert "docs/cli.md" in capsys.readouterr().err
    assert pages.main([]) == 0 and pages.main(["--check"]) == 0
