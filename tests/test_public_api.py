"""The notebook API of ``mission`` stays the same objects whatever has been imported.

Issue 14: ``mission.run`` is a function, but importing the old ``mission.run`` module
rebound the package attribute to the module, and a second call in a notebook raised
``TypeError: 'module' object is not callable``.
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil

import mission


def _import_every_submodule() -> list[str]:
    names = [
        info.name
        for info in pkgutil.walk_packages(mission.__path__, prefix=f"{mission.__name__}.")
        if not info.name.endswith(".__main__")  # `python -m` entry points run on import
        # an optional extra's module, without its extra installed
        and not (info.name == "mission.gym" and importlib.util.find_spec("gymnasium") is None)
    ]
    for name in names:
        importlib.import_module(name)
    return names


def test_public_names_survive_importing_every_submodule() -> None:
    before = {name: getattr(mission, name) for name in mission.__all__}
    _import_every_submodule()
    for name in mission.__all__:
        first, second = getattr(mission, name), getattr(mission, name)
        assert first is second is before[name], name
        assert callable(first) and not isinstance(first, type(mission)), name


def test_no_submodule_is_named_like_a_public_attribute() -> None:
    direct = {
        name.rpartition(".")[2]
        for name in _import_every_submodule()
        if name.count(".") == 1  # mission.X, the ones that become attributes of mission
    }
    assert not direct & set(mission.__all__)


def test_dir_lists_the_lazy_public_names() -> None:
    assert set(mission.__all__) <= set(dir(mission))
