"""`viploco-eval --levels`: the accepted forms and the messages for the others."""

import re

import pytest

from viploco.cli.eval import _levels, main


@pytest.mark.parametrize(("text", "levels"), [
    ("0-9", tuple(range(10))), ("5-5", (5,)), ("3", (3,)), (" 0,3,5 ", (0, 3, 5))])
def test_accepted_forms(text, levels):
    assert _levels(text) == levels


@pytest.mark.parametrize(("text", "message"), [
    ("3-1", "runs backwards; write it low-high, e.g. '1-3'"),
    ("1-2-3", "must look like '0-9' or '0,3,5'"),
    ("a-b", "must look like"),
    ("-1", "must look like"),
    ("0-10", "within 0..9"),
    ("", "within 0..9")])
def test_rejected_forms_name_the_fix(text, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        _levels(text)


def test_cli_reports_a_backwards_range_as_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--robot", "go1", "--levels", "9-0"])
    assert e.value.code == 2 and "runs backwards" in capsys.readouterr().err
