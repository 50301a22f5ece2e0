"""mjx_edp: Efficient Diffusion Policies (Kang et al., NeurIPS 2023) on MuJoCo MJX tasks, in JAX."""

__version__ = "0.1.0"


def _quiet_optional_warp() -> None:
    """mujoco-mjx imports its optional Warp backend when `mujoco.mjx` is first imported and, when
    the `warp` package is absent, `print`s "Failed to import warp: ..." and "Failed to import
    mujoco_warp: ..." to stdout. MJX's JAX backend (ours) does not need Warp, so this finder runs
    that one module with stdout captured and passes on whatever else it printed. Installed at
    package import, before anything of ours imports `mujoco.mjx`; lazy: nothing is imported here.
    """
    import contextlib
    import importlib.abc
    import importlib.machinery
    import io
    import sys

    name = "mujoco.mjx.warp"
    noise = ("Failed to import warp:", "Failed to import mujoco_warp:")

    class QuietWarpFinder(importlib.abc.MetaPathFinder):
        def find_spec(self, fullname, path, target=None):
            if fullname != name or name in sys.modules:
                return None
            spec = importlib.machinery.PathFinder.find_spec(fullname, path, target)
            loader = getattr(spec, "loader", None)
            if loader is None or not hasattr(loader, "exec_module"):
                return spec
            exec_module = loader.exec_module

            def quiet_exec_module(module):
                printed = io.StringIO()
                try:
                    with contextlib.redirect_stdout(printed):
                        exec_module(module)
                finally:
                    rest = [
                        line
                        for line in printed.getvalue().splitlines(keepends=True)
                        if not line.startswith(noise)
                    ]
                    sys.stdout.write("".join(rest))

            loader.exec_module = quiet_exec_module
            return spec

    if not any(type(f).__name__ == "QuietWarpFinder" for f in sys.meta_path):
        sys.meta_path.insert(0, QuietWarpFinder())


_quiet_optional_warp()
