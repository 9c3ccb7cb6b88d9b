"""The module paths before the layers (cctm_model.model, .fitting, ...) still import, as the
module that now holds their code, with a DeprecationWarning naming the new path."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from cctm_model import _moved


@pytest.mark.parametrize("old, new", sorted(_moved.MOVED.items()))
def test_an_old_path_is_the_new_module_and_warns(old, new):
    code = (
        "import importlib, warnings\n"
        "warnings.simplefilter('error')\n"
        f"new = importlib.import_module('cctm_model.{new}')\n"
        "try:\n"
        f"    importlib.import_module('cctm_model.{old}')\n"
        "except DeprecationWarning as w:\n"
        "    print(w)\n"
        "warnings.simplefilter('ignore')\n"
        f"old = importlib.import_module('cctm_model.{old}')\n"
        "public = [n for n in dir(new) if not n.startswith('__')]\n"
        "assert old is new or all(getattr(old, n) is getattr(new, n) for n in public), (old, new)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == f"cctm_model.{old} is deprecated: import cctm_model.{new} instead"


def test_from_import_of_an_old_name(monkeypatch):
    import cctm_model

    # as in a fresh process: whatever imported the old path before this test is forgotten
    monkeypatch.delitem(sys.modules, "cctm_model.fitting", raising=False)
    monkeypatch.delattr(cctm_model, "fitting", raising=False)
    with pytest.warns(
        DeprecationWarning, match="cctm_model.fitting is deprecated: import cctm_model.estimation instead"
    ):
        from cctm_model import fitting
    assert fitting.fit_tags is importlib.import_module("cctm_model.estimation.tag_fit").fit_tags


def test_an_unknown_name_is_still_an_import_error():
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("cctm_model.no_such_module")


@pytest.mark.filterwarnings("ignore:cctm_model.(calibrate|fit_muscle|sweep) is deprecated:DeprecationWarning")
@pytest.mark.parametrize("old, cli", sorted(_moved.MAINS.items()))
def test_an_old_entry_point_module_keeps_its_main(old, cli):
    """cctm_model.calibrate.main & co. (the console entry points before cli/) are the cli's."""
    module = importlib.import_module(f"cctm_model.{old}")
    assert module.main is importlib.import_module(f"cctm_model.{cli}").main
    library = importlib.import_module(f"cctm_model.{_moved.MOVED[old]}")
    name = next(n for n in dir(library) if not n.startswith("_") and callable(getattr(library, n)))
    assert getattr(module, name) is getattr(library, name)
    with pytest.raises(AttributeError):
        module.no_such_name
