"""The import paths of the flat layout (before the subpackages) as aliases of the new modules.

``import f1_env.qss`` gives the module object of :mod:`f1_env.reference.qss` itself (not a
copy), so attributes, monkeypatches and ``isinstance`` checks agree under both names.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import types

# old module name (under f1_env) -> new module(s); two names merge their public attributes.
MOVED: dict[str, tuple[str, ...]] = {
    "params": ("f1_env.physics.params",),
    "tyre": ("f1_env.physics.tyre",),
    "powertrain": ("f1_env.physics.powertrain",),
    "dynamics": ("f1_env.physics.dynamics",),
    "trackdata": ("f1_env.track.data",),
    "tracks": ("f1_env.track.builtin",),
    "qss": ("f1_env.reference.qss",),
    "sensitivity": ("f1_env.reference.sensitivity", "f1_env.envs.closed_loop"),
    "core": ("f1_env.envs.core",),
    "rollout": ("f1_env.envs.rollout",),
    "simulate": ("f1_env.envs.simulate",),
    "env": ("f1_env.envs.gym_env", "f1_env.envs.vector_env"),
    "sb3": ("f1_env.envs.sb3",),
    "optimal": ("f1_env.ocp",),
    "render": ("f1_env.viz.render",),
    "plots": ("f1_env.viz.plots",),
    "atomic": ("f1_env.util.atomic",),
    "progress": ("f1_env.util.progress",),
}


def load(old: str) -> types.ModuleType:
    """The module that ``f1_env.<old>`` names."""
    targets = [importlib.import_module(t) for t in MOVED[old]]
    if len(targets) == 1:
        return targets[0]
    merged = types.ModuleType(f"f1_env.{old}", targets[0].__doc__)
    for module in targets:
        merged.__dict__.update({k: v for k, v in vars(module).items() if not k.startswith("__")})
    return merged


class _AliasFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        package, _, old = fullname.rpartition(".")
        if package == "f1_env" and old in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        # The existing module is returned; the import system keeps its __name__ and __spec__.
        return load(spec.name.rpartition(".")[2])

    def exec_module(self, module):
        pass


def install() -> None:
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _AliasFinder())
