"""Families of simulated datasets for studies: one base config, several unmodelled effects, several seeds.

    from fgcal.sim.variants import make_variants, realistic_effects
    from fgcal.sim.simulate import load_sim_config

    base = "configs/sim/eye_in_hand_charuco.yaml"
    effects = {"exact": {}, **realistic_effects(load_sim_config(base))}
    for v in make_variants(base, effects, seeds=[0, 1], out_dir="/tmp/family", overrides={"mode": "corners"}):
        print(v.name, v.seed, v.path)

An effect mapping holds keys of the ``unmodelled:`` block (:data:`fgcal.sim.effects.UNMODELLED_KEYS`) and the
camera-response keys of ``render:`` (:data:`RENDER_EFFECT_KEYS`); :func:`effect_overrides` routes them into
simulation-config overrides, the same way ``fgcal simulate --effect KEY=VALUE`` does.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fgcal.errors import InputError
from fgcal.sim.effects import UNMODELLED_KEYS
from fgcal.sim.simulate import SimConfig, SimConfigError, load_sim_config, simulate

log = logging.getLogger(__name__)

#: ``render:`` keys that are camera effects the solve does not model (images mode only)
RENDER_EFFECT_KEYS = ("gamma", "jpeg_quality")
EFFECT_KEYS = UNMODELLED_KEYS + RENDER_EFFECT_KEYS

#: the realistic sizes of :func:`realistic_effects`, with why (docs/studies/study-unmodelled.md)
REALISTIC = {
    "compliance_rad_per_nm": {1: 12e-6, 2: 15e-6},   # shoulder, elbow: fgcal's real UR10 + tracker estimates
    "payload": {"mass_kg": 0.5, "com_m": [0.0, 0.0, 0.05]},   # target / camera + bracket on the flange
    "periodic_amplitude_rad": [1e-4, 3e-5],          # harmonics 1, 2: ring-encoder eccentricity e / R
    "backlash_rad": 2e-4,                            # lost motion of a strain-wave gear (<= 1 arcmin)
    "lens": {"rational": [0.02, -0.05, 0.03], "thin_prism": [8e-4, 0.0, -6e-4, 0.0]},
    "decentred_lens": {"centre_offset_px": [6.0, -4.0]},   # distortion centre off the principal point
    "print_scale": 1.005,                            # a printer's 0.3-1 % scale error
    "flatness": {"shape": "bend_x", "amplitude_m": 5e-4},   # a printed sheet on a board: 0.2-1 mm
    "tool_pose_jitter": {"sigma_m": 3e-4, "sigma_rad": 3e-4},
    "camera_response": {"gamma": 2.2, "jpeg_quality": 90},
}


@dataclass(frozen=True)
class Variant:
    """One simulated dataset of a family: the effect's ``name``, its ``seed``, the folder and the effect keys."""

    name: str
    seed: int
    path: Path
    effects: dict


def effect_overrides(effects: Mapping[str, Any], where: str = "effects") -> dict:
    """Effect keys -> ``load_sim_config`` overrides (``{"unmodelled": {...}, "render": {...}}``); an unknown key is
    an InputError naming ``where`` and the known keys."""
    unknown = sorted(set(effects) - set(EFFECT_KEYS))
    if unknown:
        raise InputError(f"{where}: unknown effect(s) {unknown}; known: {list(EFFECT_KEYS)}")
    out: dict[str, dict] = {}
    un = {k: v for k, v in effects.items() if k in UNMODELLED_KEYS}
    render = {k: v for k, v in effects.items() if k in RENDER_EFFECT_KEYS}
    if un:
        out["unmodelled"] = un
    if render:
        out["render"] = render
    return out


def effects_from_arguments(items: Iterable[str]) -> dict:
    """``["print_scale=1.01", "flatness={shape: bump, amplitude_m: 5.0e-4}"]`` (``--effect`` values: the value
    is YAML, so write 5.0e-4, not 5e-4, which YAML reads as text) -> an effect mapping; a malformed item is a
    SimConfigError naming it."""
    from fgcal.io.yamlio import parse_yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = str(item).partition("=")
        key = key.strip()
        if not sep or not key:
            raise SimConfigError(f"--effect {item!r}: expected KEY=VALUE with KEY one of {list(EFFECT_KEYS)}")
        out[key] = parse_yaml(text, f"--effect {key}", SimConfigError)
    effect_overrides(out, "--effect")    # the keys are checked here, the values when the config is loaded
    return out


def merge_overrides(overrides: Mapping[str, Any], effects: Mapping[str, Any]) -> dict:
    """``overrides`` with the :func:`effect_overrides` of ``effects`` merged into its ``unmodelled`` / ``render``."""
    out = dict(overrides)
    for block, keys in effect_overrides(effects).items():
        out[block] = {**dict(out.get(block) or {}), **keys}
    return out


def make_variants(base_config: str | Path, effects: Mapping[str, Mapping[str, Any]], seeds: Iterable[int],
                  out_dir: str | Path, overrides: Mapping[str, Any] | None = None, workers: int = 1,
                  force: bool = False, progress: Callable[[Variant], None] | None = None) -> list[Variant]:
    """Simulate every (effect, seed) of a family into ``out_dir/<name>-seed<seed>``.

    Args:
        base_config: a ``fgcal-sim/1`` file. effects: variant name -> effect mapping (``{}``: the exact model).
        seeds: the seeds (each replaces the config's ``seed``; the same seed gives every variant the same
            robot, configurations and noise: only the effect differs).
        overrides: ``load_sim_config`` overrides for every variant (``mode``, ``n_calibration``, ``samples`` ...).
        workers: render threads; force: replace existing folders; progress: called after each dataset.
    """
    out = Path(out_dir)
    made = []
    for name, eff in effects.items():
        if not name or "/" in name or name.startswith("."):
            raise InputError(f"make_variants: {name!r} is not a usable folder name")
        effect_overrides(eff, f"make_variants: {name}")
        for seed in seeds:
            cfg = load_sim_config(base_config, {**merge_overrides(overrides or {}, eff), "seed": int(seed)})
            check_effects_apply(cfg, eff, f"make_variants: {name}")
            path = simulate(cfg, out / f"{name}-seed{int(seed)}", force=force, workers=workers)
            v = Variant(name, int(seed), path, dict(eff))
            log.info("simulated %s seed %d -> %s", name, seed, path)
            made.append(v)
            if progress is not None:
                progress(v)
    return made


def check_effects_apply(config: SimConfig, effects: Mapping[str, Any], where: str) -> None:
    """A camera-response effect (gamma, JPEG) without rendered images would be silently ignored: an error."""
    render = sorted(set(effects) & set(RENDER_EFFECT_KEYS))
    if render and config.mode != "images":
        raise SimConfigError(f"{where}: {render} act on rendered images; the config's mode is {config.mode!r}")


def realistic_effects(config: SimConfig) -> dict[str, dict]:
    """Variant name -> effect mapping of every unmodelled effect that applies to this cell, at the sizes of
    :data:`REALISTIC` (compliance needs the robot's mass model; flatness a board; tool-pose jitter
    ``samples: tool_poses``; the camera response images mode)."""
    robot = config.scene.robot_nominal
    n = robot.n_joints
    out: dict[str, dict] = {}
    if robot.mass_model is not None:
        c = np.zeros(n)
        for j, v in REALISTIC["compliance_rad_per_nm"].items():
            if j < n:
                c[j] = v
        out["compliance"] = {"compliance": {"rad_per_nm": c.tolist(), "payload": dict(REALISTIC["payload"])}}
    out["joint_periodic"] = {"joint_periodic": {"amplitude_rad": [list(REALISTIC["periodic_amplitude_rad"])] * n}}
    out["backlash"] = {"joint_backlash_rad": REALISTIC["backlash_rad"]}
    out["lens"] = {"lens": dict(REALISTIC["lens"])}
    out["decentred_lens"] = {"lens": dict(REALISTIC["decentred_lens"])}
    out["print_scale"] = {"print_scale": REALISTIC["print_scale"]}
    if config.scene.board is not None:
        out["flatness"] = {"flatness": dict(REALISTIC["flatness"])}
    if config.samples == "tool_poses":
        out["tool_pose_jitter"] = {"tool_pose_jitter": dict(REALISTIC["tool_pose_jitter"])}
    if config.mode == "images":
        out["camera_response"] = dict(REALISTIC["camera_response"])
    return out
