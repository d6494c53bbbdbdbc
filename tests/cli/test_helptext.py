"""--help reads like the docstrings: wrapped lines joined, structure kept (viploco.cli.helptext)."""

import pytest

from viploco.cli.helptext import install, join_wrapped_lines


def test_wrapped_lines_are_joined_and_structure_is_kept():
    doc = """First line of a field docstring that wraps
    (here) and goes on with --a-flag and
    more words.

    Second paragraph:
    - an item that
      wraps
    - another item
    1. numbered

        indented code
    """
    assert join_wrapped_lines(doc).split("\n") == [
        ("First line of a field docstring that wraps (here) and goes on with --a-flag and "
         "more words."),
        "",
        "Second paragraph:",
        "- an item that",
        "  wraps",
        "- another item",
        "1. numbered",
        "",
        "    indented code",
    ]


def test_clean_text_is_unchanged():
    assert join_wrapped_lines("One line.") == "One line."
    assert join_wrapped_lines("a\n\nb") == "a\n\nb"


def test_train_help_prints_a_wrapped_docstring_as_one_sentence(monkeypatch, capsys):
    """TrainArgs.time_limit_s wraps after '(compilation' in the source; before the fix the
    help broke the line there and after every other wrapped line."""
    from viploco.cli.train import parse_args

    monkeypatch.setenv("COLUMNS", "120")  # one column of help, ~110 characters wide
    install()
    install()  # idempotent
    with pytest.raises(SystemExit):
        parse_args(["--help"])
    lines = [line for line in capsys.readouterr().out.splitlines() if "Stop cleanly" in line]
    assert len(lines) == 1
    assert "since the start (compilation included): the iteration" in lines[0]
