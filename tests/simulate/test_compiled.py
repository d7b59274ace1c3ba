"""simulate.compiled.helper: the compiled helper only where it has what a module needs."""

from __future__ import annotations

import types

from simulate import compiled


def test_a_helper_lacking_a_function_reads_as_not_built(monkeypatch):
    old_build = types.ModuleType("simulate._cast")
    old_build.skin = lambda *a: None
    monkeypatch.setattr(compiled, "_cast", old_build)
    assert compiled.helper("skin") is old_build
    assert compiled.helper("skin", "refine") is None       # built from an older _cast.c
    monkeypatch.setattr(compiled, "_cast", None)
    assert compiled.helper("skin") is None


def test_the_built_helper_has_what_each_module_asks_for():
    from simulate import embree, raycast, scan, skinning

    if compiled._cast is None:
        assert embree._cast is raycast._compiled is scan._compiled is skinning._cast is None
    else:
        assert embree._cast is raycast._compiled is scan._compiled is skinning._cast is compiled._cast
