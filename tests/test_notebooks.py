"""The notebooks under experiments/notebooks: valid nbformat-4 JSON whose code compiles
(fast), and the quickstart executed top to bottom on CPU (slow: ~10 minutes on a cold
compilation cache)."""

import ast
import json
import os
import sys
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "experiments" / "notebooks").glob("*.ipynb"))


def _code_cells(path: Path) -> list[str]:
    nb = json.loads(path.read_text())
    assert nb["nbformat"] == 4 and nb["cells"], path
    out = []
    for cell in nb["cells"]:
        assert cell["cell_type"] in ("markdown", "code")
        if cell["cell_type"] == "code":
            assert cell.get("outputs", []) == [], f"{path.name}: committed with outputs"
            src = "".join(cell["source"])
            # IPython magics (%pip, !cmd) are not Python: the install step is the README's.
            out.append("\n".join(ln for ln in src.splitlines()
                                 if not ln.lstrip().startswith(("%", "!"))))
    return out


def test_notebooks_exist_and_their_code_compiles():
    assert NOTEBOOKS, "experiments/notebooks/ has no notebook"
    for nb in NOTEBOOKS:
        for i, src in enumerate(_code_cells(nb)):
            ast.parse(src, filename=f"{nb.name}[{i}]")


@pytest.mark.slow
def test_quickstart_runs_top_to_bottom(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    shown = []
    try:
        import IPython.display  # noqa: F401
        monkeypatch.setattr("IPython.display.display", lambda obj: shown.append(obj))
    except ImportError:  # a dev install without Jupyter: a stand-in display module
        mod = types.ModuleType("IPython.display")
        mod.Image = lambda path: path
        mod.display = lambda obj: shown.append(obj)
        pkg = types.ModuleType("IPython")
        pkg.display = mod
        # what matplotlib reads once an "IPython" module is loaded: no shell, a recent version
        pkg.get_ipython = lambda: None
        pkg.version_info = (9, 0, 0)
        monkeypatch.setitem(sys.modules, "IPython", pkg)
        monkeypatch.setitem(sys.modules, "IPython.display", mod)
    scope: dict = {"__name__": "__main__"}
    for i, src in enumerate(_code_cells(ROOT / "experiments" / "notebooks" / "quickstart.ipynb")):
        exec(compile(src, f"quickstart[{i}]", "exec"), scope)  # noqa: S102
    out = tmp_path / "quickstart_out"
    for f in ("view.png", "success_return.png", "eval_mppi/results.json",
              "eval_none/results.json", "run/metrics.jsonl"):
        assert (out / f).stat().st_size > 0, f
    assert len(shown) >= 3  # the view, the Fig-4 overlay, the Fig-5 plot
    assert os.path.exists(out / "run" / "policy")
