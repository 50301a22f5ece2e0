"""Loading Gymnasium's packaged MJCF files (gym v2 models, loaded at run time, never copied)."""

from __future__ import annotations

import os

import mujoco

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


def gymnasium_asset(filename: str) -> str:
    try:
        import gymnasium
    except ImportError as e:  # pragma: no cover - gymnasium is a core dependency
        raise ImportError(
            "mjx_edp builds its locomotion models from Gymnasium's MJCF files: "
            "`pip install gymnasium[mujoco]`"
        ) from e
    path = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", filename)
    if not os.path.exists(path):
        raise FileNotFoundError(f"Gymnasium asset {filename!r} not found at {path}")
    return path


def load_spec(filename: str) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(gymnasium_asset(filename))
    # MJX reads its culling options (`max_geom_pairs`, `max_contact_points`) from numeric_data by
    # *object id*, which is only right when no other numeric precedes them (with ant.xml's
    # `init_qpos` first, mujoco-mjx 3.17 made zero contact slots and the ant fell through the
    # floor): drop any numerics the asset ships.
    for numeric in list(spec.numerics):
        spec.delete(numeric)
    return spec


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """`spec.compile()`, with the compiler's `settotalmass` (half_cheetah.xml: 14) applied to the
    compiled model instead: MuJoCo deprecates the attribute, and scaling afterwards with
    `mj_setTotalmass` + `mj_setConst` gives the same model, bit for bit (tests/test_env_fidelity.py)."""
    total = spec.compiler.settotalmass
    if total <= 0:
        return spec.compile()
    spec.compiler.settotalmass = -1.0
    model = spec.compile()
    mujoco.mj_setTotalmass(model, total)
    mujoco.mj_setConst(model, mujoco.MjData(model))
    return model


def apply_solver_options(
    spec: mujoco.MjSpec,
    *,
    integrator: str | None = None,
    iterations: int | None = None,
    ls_iterations: int | None = None,
    timestep: float | None = None,
) -> None:
    """Override the model's <option> values in place; None keeps the XML's own value."""
    if integrator is not None:
        if integrator not in _INTEGRATORS:
            raise ValueError(f"unknown integrator {integrator!r}; valid: {sorted(_INTEGRATORS)}")
        spec.option.integrator = _INTEGRATORS[integrator]
    if iterations is not None:
        spec.option.iterations = int(iterations)
    if ls_iterations is not None:
        spec.option.ls_iterations = int(ls_iterations)
    if timestep is not None:
        spec.option.timestep = float(timestep)


def add_contact_culling(
    spec: mujoco.MjSpec, max_geom_pairs: int | None, max_contact_points: int | None
) -> None:
    """MJX's own narrow-phase culling (it has no broad phase): test only the `max_geom_pairs`
    nearest pairs per geom-type group and keep the `max_contact_points` deepest contacts."""
    if max_geom_pairs is not None:
        spec.add_numeric(name="max_geom_pairs", data=[float(max_geom_pairs)])
    if max_contact_points is not None:
        spec.add_numeric(name="max_contact_points", data=[float(max_contact_points)])
