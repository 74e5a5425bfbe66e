"""The README's Python examples run as written (in a scratch directory)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def examples() -> list[str]:
    """The ``python`` blocks of the README's "Embedding streamrec" section, in order."""
    text = README.read_text()
    section = text.split("## Embedding streamrec", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_the_embedding_examples_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocks = examples()
    assert len(blocks) == 2, "the README's embedding section lost an example"
    here = os.getcwd()
    os.chdir(tmp_path)
    try:
        scope: dict[str, object] = {"__name__": "readme"}
        for block in blocks:  # one namespace: the second example goes on from the first
            exec(compile(block, str(README), "exec"), scope)
    finally:
        os.chdir(here)
    out = capsys.readouterr().out.splitlines()
    found = scope["found"]
    assert isinstance(found, list) and found, "the recognizer found no motion"
    # the first example prints every motion it found; the live loop finds the same ones
    assert len(out) == 2 * len(found)
    assert [line.split()[1] for line in out[len(found) :]] == [e.label for e in found]
    assert (tmp_path / "take.npz").is_file()


def test_every_public_name_is_what_it_says_after_every_module_is_imported() -> None:
    """``streamrec.NAME`` stays the function or class even where a submodule of that name
    was imported first (an import sets the package's attribute to the module)."""
    import importlib
    import pkgutil
    import types

    import streamrec

    for info in pkgutil.walk_packages(streamrec.__path__, "streamrec."):
        if ".view" in info.name or info.name.endswith("__main__"):
            continue  # (aiohttp is optional; __main__ runs the command)
        importlib.import_module(info.name)
    for name in streamrec.__all__:
        value = getattr(streamrec, name)
        assert not isinstance(value, types.ModuleType), f"streamrec.{name} is a module"
    assert callable(streamrec.train) and streamrec.train.__module__ == "streamrec.training.trainer"
