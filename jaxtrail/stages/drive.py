"""The drive stage: a finished run's classifiers and heads follow the papers' courses.

Run by ``jaxtrail drive`` (:mod:`jaxtrail.cli.drive`) and by ``jaxtrail reproduce``.
Reads the run's two classifier folders, ``FEATURES_DIR`` (the heads' training split),
``PRED_DIR`` (``manifest.json``, ``heads.npz``, ``test.npz``), the threshold stage's
``threshold.json`` and the latency stage's ``summary.json``, and writes into ``DRIVE_DIR`` (docs/CONTRACTS.md, drive):

* ``drive.json``: per course and policy row the episodes' metrics
  (:mod:`jaxtrail.drive.metrics`), their mean and std and the recovery from disturbances
  pooled over the episodes, each row's paired comparison with ground alone of its latency profile
  (recovery rate, interventions per 100 m from disturbances and from other departures, each
  difference with a 95% paired-bootstrap interval over the episodes, :mod:`jaxtrail.drive.compare`),
  the rows, the latencies, the oracle's check (on the course without disturbances) and the
  disturbed oracle's (the controller's ceiling) at the main profile's fused latency and at the
  papers' 1.92 s, the heads' refit check, their calibration slopes and the timings;
* ``metrics.csv``: one row per course x policy x episode;
* ``trajectories.npz``: per course the robots' positions ``[R, E, T, 2]`` and the
  decisions' flags (active, intervened, fused, disturbed), for the figures;
* ``figures/``: each course's trajectories (interventions marked), the trade-off of
  interventions per 100 m against mean latency over the threshold grid, and
  ``episode.gif`` (one gated episode: map, both views, the probabilities, the gate).

The heads are the fuse stage's first seeds (``PRED_DIR/heads.npz``), checked against its
test predictions (``head_agreement``: the share of test pairs given the same class). Every policy
row of a course drives in one vmapped call, over the same episodes' keys and so the same
disturbances (``drive.disturbance_rate``, :mod:`jaxtrail.drive.disturbances`): paired rows. A course's episodes are the same whichever
courses are driven with it, in any order (:func:`plan_courses`, docs/METHOD.md, control and
platform): its scenery and episode keys are its own (:func:`jaxtrail.drive.courses.course_key`),
its step cap is 1.5 x its own length, and it renders flat or hilly by its own terrain. The
courses of one renderer share one compiled program (sceneries padded to common shapes,
:func:`jaxtrail.drive.scenery.sceneries`, records to the longest cap, then cut to the course's).
"""

from __future__ import annotations

import csv
import functools
import io as _io
import logging
import os
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import bootstrap, contracts, drive, io
from jaxtrail.configs import DriveConfig, FusionConfig, LatencyConfig
from jaxtrail.drive import compare, metrics, policies
from jaxtrail.drive.episodes import episode_keys, first_records, run_episodes
from jaxtrail.world.config import WorldConfig

_log = logging.getLogger(__name__)

DRIVE_FILE = contracts.DRIVE_FILE
#: What :func:`run_drive` writes into its folder.
OUTPUT_FILES = (DRIVE_FILE, "metrics.csv", "trajectories.npz", "figures")


def fit_combos(features_dir: str, predictions_dir: str, names, fusion_cfg: FusionConfig, seed: int,
               log: Callable = _log.info) -> tuple[list[policies.Combo], dict]:
    """The heads ``names`` (``<head>_<input>``) as the fuse stage fitted their first seed.

    Read from ``PRED_DIR/heads.npz`` (in the structure of the head's fit on the training
    split's shapes); a run without that file gets them refitted (same key, data and
    options as the fuse stage's first seed), which takes as long as the fuse stage did.
    A head whose scores are not probabilities (the SVM) also gets its calibration slope,
    ``calibration__<name>`` of ``heads.npz``, the one the fuse stage fitted on the fusion
    split's out-of-fold scores (:mod:`jaxtrail.fusion.calibrate`): the controller steers by
    ``softmax(slope * scores)`` (:mod:`jaxtrail.drive.policies`). Without ``heads.npz`` the
    slope is fitted again the fuse stage's way, on ``PRED_DIR/fusion.npz``'s
    ``oof_scores__<name>``.

    Returns:
      ``(combos, agreement)``: the fitted :class:`jaxtrail.drive.policies.Combo` list and,
      per name, the share of test pairs on which they give the fuse stage's class.

    Raises:
      ValueError: a name the run did not fit, naming the run's combos; a heads file
        whose arrays do not fit the head; an SVM combo without its slope (naming the file
        and the key).
    """
    from jaxtrail import contracts, fusion

    manifest = contracts.read_manifest(predictions_dir)
    fitted = [c["name"] for c in manifest.get("combos", [])]
    bad = [n for n in names if n not in fitted]
    if bad:
        raise ValueError(f"drive: the run at {predictions_dir} has no head(s) {bad}; it fitted {fitted}")
    train_split, data = contracts.read_fit_split(features_dir)
    test = contracts.read_features(features_dir, "test")
    predicted, _ = contracts.read_predictions(predictions_dir)
    heads_path = os.path.join(predictions_dir, contracts.HEADS_FILE)
    stored = contracts.read_heads(predictions_dir)[0] if os.path.isfile(heads_path) else None
    key = jax.random.split(jax.random.key(seed), fusion_cfg.seeds)[0]
    combos, agreement = [], {}
    for name in names:
        head_name, kind = name.rsplit("_", 1)
        section = fusion_cfg.section(head_name)
        head = section.head()
        inputs, labels = fusion.select_inputs(data, kind), jnp.asarray(data["label"], jnp.int32)
        if stored is not None:
            params = contracts.stored_head(stored, heads_path, name, head, section.hparams(), data, key)
            how = f"read from {heads_path}"
        else:
            params = jax.device_get(jax.jit(head.fit)(key, inputs, labels, section.hparams()))
            how = f"refitted on {train_split} ({heads_path} not found)"
        slope = None
        if not head.scores_are_probabilities:
            slope = _calibration(stored, heads_path, predictions_dir, name)
            log(f"drive: {name} steers by softmax({slope:.4g} x its decision values), the fuse stage's slope")
        classes = np.asarray(jax.jit(head.predict_labels)(params, fusion.select_inputs(test, kind)))
        reference = np.asarray(predicted[f"pred__{name}"])
        reference = reference[0] if reference.ndim == 2 else reference
        agreement[name] = float(np.mean(classes == reference))
        log(f"drive: {name} {how}; gives the fuse stage's class on {100 * agreement[name]:.1f}% of test pairs")
        combos.append(policies.Combo(name, head, kind, params, slope))
    return combos, agreement


def _calibration(stored, heads_path: str, predictions_dir: str, name: str) -> float:
    """The calibration slope of combo ``name`` (see :func:`fit_combos`)."""
    from jaxtrail.fusion import calibrate

    key = f"calibration__{name}"
    if stored is not None:
        if key not in stored:
            raise ValueError(f"drive: {heads_path} has no '{key}', the probability slope the controller steers "
                             f"{name} by; run the fuse stage again (it stores the slope with the heads)")
        return float(np.asarray(stored[key]))
    from jaxtrail import contracts

    split_path = os.path.join(predictions_dir, contracts.FUSION_FILE)
    split = contracts.read_fusion_split(predictions_dir) or {}
    if f"oof_scores__{name}" not in split:
        raise ValueError(f"drive: neither {heads_path} ('{key}') nor {split_path} ('oof_scores__{name}') is there "
                         f"to give {name}'s probability slope; run the fuse stage again")
    return float(calibrate.fit_slope(split[f"oof_scores__{name}"], split["label"]))


def policy_rows(combos, threshold: float, cfg: DriveConfig, main: policies.Latencies,
                grid: policies.Latencies) -> tuple[list[dict], list[policies.PolicyRow]]:
    """The table of policies (see :mod:`jaxtrail.drive.policies`): ``(meta, rows)``.

    Under ``main``'s latencies, the policies of ``cfg.policies`` other than ``grid``: ground
    alone, aerial alone, and each of ``cfg.combos`` (all: empty) always fused and gated at
    ``threshold``. With ``grid`` in ``cfg.policies``, each of ``cfg.grid_combos`` over the
    trade-off curve under ``grid``'s latencies: ground alone, every grid threshold, gated at
    ``threshold`` and always fused (a row already in the table is not repeated).
    """
    index = {c.name: i for i, c in enumerate(combos)}
    first = combos[0]
    meta, rows, seen = [], [], set()

    def add(policy, combo, tau, lat, mode=policies.GATED):
        name = combo.name if policy not in ("ground", "aerial") else None
        if (policy, name, float(tau), lat.profile) in seen:
            return
        seen.add((policy, name, float(tau), lat.profile))
        meta.append({"policy": policy, "combo": name, "threshold": float(tau), "latency": lat.profile})
        rows.append(policies.row(mode, index[combo.name], tau, lat, combo.kind))

    main_policies = set(cfg.policies) - {"grid"}
    if "ground" in main_policies:
        add("ground", first, 0.0, main)
    if "aerial" in main_policies:
        add("aerial", first, 0.0, main, mode=policies.AERIAL)
    for c in combos:
        if c.name in (cfg.combos or index):
            if "always" in main_policies:
                add("always", c, 1.0, main)
            if "gated" in main_policies:
                add("gated", c, threshold, main)
    if "grid" in cfg.policies:
        for name in cfg.grid_combos:
            c = combos[index[name]]
            add("ground", c, 0.0, grid)
            for tau in cfg.threshold_grid:
                add("grid", c, tau, grid)
            add("gated", c, threshold, grid)
            add("always", c, 1.0, grid)
    if not rows:
        raise ValueError(f"drive.policies: {list(cfg.policies)} leave no policy row to drive")
    return meta, rows


def reference_rows(meta: list[dict]) -> list[int]:
    """Per policy row, the row it is compared with (:mod:`jaxtrail.drive.compare`): ground alone
    of the same latency profile, else the first ground row, else itself."""
    grounds = {m["latency"]: i for i, m in reversed(list(enumerate(meta))) if m["policy"] == "ground"}
    first = next((i for i, m in enumerate(meta) if m["policy"] == "ground"), None)
    return [grounds.get(m["latency"], r if first is None else first) for r, m in enumerate(meta)]


@functools.lru_cache(maxsize=16)
def _late_oracle(oracle: Callable) -> Callable:
    """``oracle`` with its latency from ``policy_params`` (one compiled call for many latencies)."""

    def policy(latency_s, key, obs, state):
        return oracle(None, key, obs, state)._replace(latency_s=jnp.asarray(latency_s, jnp.float32))

    return policy


class CoursePlan(NamedTuple):
    """How one course drives (:func:`plan_courses`): its ``env`` (the flat renderer unless
    it has hills), its ``params`` (its own scenery, padded; its own step cap), ``key`` (its
    episodes' key) and ``cap`` (its step cap, ``params.max_steps_in_episode``)."""

    course: drive.Course
    env: drive.TrailEnv
    params: drive.EnvParams
    key: jax.Array
    cap: int


def env_fields(drive_cfg: DriveConfig) -> dict:
    """The :class:`jaxtrail.drive.env.EnvParams` fields ``drive_cfg`` sets (controller,
    departure rules, disturbances, station), for ``TrailEnv.params(course, ..., **fields)``."""
    return dict(
        controller=drive.Controller(drive_cfg.yaw_gain, drive_cfg.speed_gain, drive_cfg.min_speed,
                                    drive_cfg.turn_slowdown, drive_cfg.max_cycle_s),
        rules=drive_cfg.rules(), disturbances=drive_cfg.disturbances(),
        station=drive.Station(drive_cfg.drone_back_m, drive_cfg.drone_height_m, drive_cfg.drone_time_constant_s))


def plan_courses(seed: int, courses, world_cfg: WorldConfig, drive_cfg: DriveConfig,
                 render: bool = True) -> tuple[list[CoursePlan], int]:
    """Each course's plan and the records' common length (the longest cap).

    Nothing of a plan but its arrays' padding depends on the other courses or their order:
    the course's scenery and its episodes' key are both drawn from its own key,
    :func:`jaxtrail.drive.courses.course_key` of ``key(seed)`` (the keys the default
    courses had at their places in ``COURSES``), and so are its disturbances (drawn from its
    episodes' keys, :mod:`jaxtrail.drive.disturbances`, and the same for every policy row);
    its cap is 1.5 x its length; the renderer
    is the flat one unless the course has hills (``render=False``: geometry only); and the
    padding (:func:`jaxtrail.drive.scenery.pad`) changes nothing the robot sees.
    """
    courses = list(courses)
    root = jax.random.key(seed)
    sceneries = drive.sceneries(root, courses, world_cfg)
    fields = env_fields(drive_cfg)
    envs = {flat: drive.TrailEnv(world_cfg, render=render, flat=flat, same_command=drive_cfg.same_command)
            for flat in (True, False)}
    plans = []
    for course, scenery in zip(courses, sceneries):
        env = envs[not course.hilly]
        params = env.params(course, scenery=scenery, **fields)  # cap: 1.5 x its length
        plans.append(CoursePlan(course, env, params, drive.course_key(root, course), int(params.max_steps_in_episode)))
    return plans, max(p.cap for p in plans)


def drive_course(plan: CoursePlan, steps: int, policy: Callable, episodes: int, policy_params=None, *,
                 row_axes=None, env: drive.TrailEnv | None = None) -> drive.EpisodeResult:
    """``plan``'s episodes (:func:`jaxtrail.drive.episodes.run_episodes` with records of
    ``steps``, the call's common length), cut to the course's own cap. ``env``: another
    environment for the same params (the geometric one of the oracle's check)."""
    out = run_episodes(plan.key, plan.env if env is None else env, plan.params, policy, episodes, policy_params,
                       row_axes=row_axes, steps=steps)
    return first_records(jax.device_get(out), plan.cap)


def _share(recovery: dict) -> str:
    if recovery["rate"] is None:
        return "n/a"
    return f"{recovery['recovered']:.0f}/{recovery['recovered'] + recovery['failed']:.0f}"


def _label(m: dict) -> str:
    combo = f" {m['combo']}" if m["combo"] else ""
    tau = f" @{m['threshold']:.2f}" if m["policy"] in ("gated", "grid") else ""
    return f"{m['policy']}{combo}{tau} ({m['latency']})"


def run_drive(out_dir: str, *, features_dir: str, predictions_dir: str, latency_dir: str, ground_run: str,
              aerial_run: str, fusion_cfg: FusionConfig, world_cfg: WorldConfig, drive_cfg: DriveConfig,
              latency_cfg: LatencyConfig = LatencyConfig(), seed: int = 0, threshold_dir: str | None = None,
              log: Callable = _log.info) -> dict:
    """Drives every course with every policy row; writes ``out_dir`` (module docstring).

    ``threshold_dir``: the threshold stage's folder (its ``threshold.json``); None: the one
    beside the predictions, where ``jaxtrail fuse`` writes it.

    Returns:
      The ``drive.json`` payload.
    """
    from jaxtrail.drive import video
    from jaxtrail import figures

    start = time.perf_counter()
    os.makedirs(out_dir, exist_ok=True)
    ground_model, ground_params = contracts.load_classifier(ground_run)
    aerial_model, aerial_params = contracts.load_classifier(aerial_run)
    threshold = float(contracts.read_threshold(threshold_dir or predictions_dir)["threshold"])
    fitted = [f"{h}_{k}" for h in fusion_cfg.heads for k in fusion_cfg.inputs]
    names = list(dict.fromkeys([*(drive_cfg.combos or fitted), *drive_cfg.grid_combos]))
    combos, agreement = fit_combos(features_dir, predictions_dir, names, fusion_cfg, seed, log)
    summary = contracts.read_latency_summary(latency_dir)
    main = policies.latencies(drive_cfg.latency, summary, latency_cfg.link())
    grid = policies.latencies(drive_cfg.grid_latency, summary, latency_cfg.link())
    meta, rows = policy_rows(combos, threshold, drive_cfg, main, grid)
    table = policies.stack_rows(rows)
    policy = policies.make_policy(ground_model, aerial_model, combos)
    policy_params = policies.policy_params(ground_params, aerial_params, combos, table)

    courses = [drive.course(name, drive_cfg.width_m) for name in drive_cfg.courses]
    plans, steps = plan_courses(seed, courses, world_cfg, drive_cfg)
    geometric = drive.TrailEnv(world_cfg, render=False, same_command=drive_cfg.same_command)
    oracle = drive.oracle(world_cfg.beta_deg)
    late_oracle = _late_oracle(drive.oracle(world_cfg.beta_deg))
    papers = policies.latencies("papers", summary, latency_cfg.link())
    first_kind = combos[0].kind
    oracle_latencies = {"main": main.ground + main.extra[first_kind], "papers": papers.ground + papers.extra[first_kind]}
    references = reference_rows(meta)
    log(f"drive: {len(rows)} policy rows x {drive_cfg.episodes} episode(s) on {len(courses)} course(s), "
        f"eq. 7 threshold {threshold:.2f}, latencies {main.profile} (grid: {grid.profile})")

    results, per_course, arrays = [], {}, {}
    timings = {}
    for plan in plans:
        course = plan.course
        t0 = time.perf_counter()
        out = drive_course(plan, steps, policy, drive_cfg.episodes, policy_params, row_axes=policies.ROW_AXES)
        timings[course.name] = time.perf_counter() - t0
        undisturbed = plan._replace(params=plan.params._replace(disturbances=drive.Disturbances()))
        check = drive_course(undisturbed, steps, oracle, drive_cfg.episodes, env=geometric)
        values = metrics.episode_metrics(out)  # [R, E]
        stats = metrics.summarize(values)
        recovery = metrics.recovery(values)
        pairs = compare.paired(values, references)
        rows_out = []
        for r, m in enumerate(meta):
            rows_out.append({**m, "label": _label(m),
                             "episodes": {k: np.asarray(v[r]).tolist() for k, v in values.items()},
                             **{k: {"mean": stats[k]["mean"][r], "std": stats[k]["std"][r]} for k in stats},
                             "recovery": {k: v[r] for k, v in recovery.items()},
                             "paired": {**pairs[r], "reference": _label(meta[references[r]])}})
        oracle_values = metrics.episode_metrics(check)
        per_course[course.name] = {
            "length_m": course.length_m, "hilly": course.hilly, "steps_cap": plan.cap,
            "rows": rows_out,
            "oracle": {**{k: np.asarray(v).tolist() for k, v in oracle_values.items()},
                       "interventions": np.asarray(check.interventions).tolist()},
            "seconds": timings[course.name],
            "decisions": int(np.asarray(out.active).sum()),
        }
        if drive_cfg.disturbance_rate > 0:  # the controller's ceiling: the oracle, disturbed as every row,
            # at the main profile's fused latency and at the papers' (one call, two rows)
            lats = jnp.asarray([oracle_latencies["main"], oracle_latencies["papers"]], jnp.float32)
            disturbed = drive_course(plan, steps, late_oracle, drive_cfg.episodes, lats, row_axes=0, env=geometric)
            disturbed_values = metrics.episode_metrics(disturbed)
            disturbed_recovery = metrics.recovery(disturbed_values)
            for r, (name, profile) in enumerate((("oracle_disturbed", main.profile), ("oracle_disturbed_papers", "papers"))):
                per_course[course.name][name] = {
                    **{k: np.asarray(v[r]).tolist() for k, v in disturbed_values.items()},
                    "latency_s": float(lats[r]), "latency": profile,
                    "recovery": {k: v[r] for k, v in disturbed_recovery.items()}}
        arrays[f"{course.name}__position"] = np.asarray(out.position, np.float32)
        arrays[f"{course.name}__active"] = np.asarray(out.active)
        arrays[f"{course.name}__intervened"] = np.asarray(out.intervened)
        arrays[f"{course.name}__fused"] = np.asarray(out.fused)
        arrays[f"{course.name}__disturbed"] = np.asarray(out.disturbed)
        arrays[f"{course.name}__vertices"] = np.asarray(course.vertices, np.float32)
        results.append(out)
        worst = max(rows_out, key=lambda row: row["interventions_per_100m"]["mean"])
        log(f"drive: {course.name}: {per_course[course.name]['decisions']} decisions in {timings[course.name]:.1f} s; "
            f"oracle interventions {np.asarray(check.interventions).tolist()}; most interventions: "
            f"{worst['label']} {worst['interventions_per_100m']['mean']:.2f} per 100 m")
        if drive_cfg.disturbance_rate > 0:
            rec = per_course[course.name]["oracle_disturbed"]["recovery"]
            most = max(rows_out, key=lambda row: row["recovery"]["rate"] or 0.0)
            log(f"drive: {course.name}: {rec['disturbances']:.0f} disturbance(s) per row; recovered (of resolved): "
                f"{rows_out[0]['label']} {_share(rows_out[0]['recovery'])}, most: {most['label']} "
                f"{_share(most['recovery'])}; the oracle {_share(rec)} at {1000 * oracle_latencies['main']:.1f} ms, "
                f"{_share(per_course[course.name]['oracle_disturbed_papers']['recovery'])} at the papers' "
                f"{oracle_latencies['papers']:.2f} s")

    payload = {
        "format": "jaxtrail.drive/3",
        "threshold": threshold,
        "courses": per_course,
        "latencies": {"main": main._asdict(), "grid": grid._asdict()},
        "head_agreement": agreement,
        "calibration": {c.name: c.calibration for c in combos if c.calibration is not None},
        "episodes": drive_cfg.episodes,
        "paired": {"method": "paired bootstrap over episodes (jaxtrail.drive.compare)", "n_boot": bootstrap.N_BOOT,
                   "seed": bootstrap.SEED, "level": 0.95},
        "oracle_latencies": oracle_latencies,
        "steps_cap": steps,
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in vars(drive_cfg).items()},
        "seconds": time.perf_counter() - start,
    }
    io.write_with(os.path.join(out_dir, "trajectories.npz"), lambda f: np.savez(f, **arrays))
    io.write_bytes(os.path.join(out_dir, "metrics.csv"), _csv(per_course).encode())
    fig_dir = os.path.join(out_dir, "figures")
    written = figures.write_drive_figures(payload, arrays, fig_dir)
    if drive_cfg.video:  # episode 0 of the first gated row, on zigzag300 if driven
        names = [c.name for c in courses]
        c = names.index("zigzag300") if "zigzag300" in names else 0
        r = next((i for i, m in enumerate(meta) if m["policy"] == "gated"), 0)
        plan = plans[c]
        written["video"] = video.write_episode_gif(
            os.path.join(fig_dir, "episode.gif"), result=jax.tree.map(lambda x: x[r, 0], results[c]),
            key=episode_keys(plan.key, drive_cfg.episodes)[0], course=plan.course, env=plan.env, params=plan.params,
            meta=meta[r])
    payload["figures"] = {k: os.path.relpath(v, out_dir) for k, v in written.items()}
    payload["seconds"] = time.perf_counter() - start
    io.write_json(os.path.join(out_dir, DRIVE_FILE), payload)
    log(f"drive: wrote {out_dir}/{DRIVE_FILE}, metrics.csv, trajectories.npz, figures/ "
        f"({payload['seconds']:.0f} s)")
    return payload


def _csv(per_course: dict) -> str:
    buffer = _io.StringIO()
    names = list(metrics.METRICS)
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["course", "policy", "combo", "threshold", "latency", "episode", *names])
    for course, entry in per_course.items():
        for row in entry["rows"]:
            for e in range(len(row["episodes"][names[0]])):
                writer.writerow([course, row["policy"], row["combo"] or "", f"{row['threshold']:.4g}", row["latency"], e,
                                 *(f"{row['episodes'][k][e]:.6g}" for k in names)])
    return buffer.getvalue()


# The drive stage of jaxtrail reproduce (jaxtrail.pipeline.STAGES). The heads' and the link's
# options reach its key through the fuse and latency stages' keys.
INPUTS = ("train_ground", "train_aerial", "extract", "threshold", "fuse", "latency")
SECTIONS = ("drive", "world", "seed")


def enabled(cfg) -> bool:
    """The closed loop runs unless ``drive.enabled`` is off."""
    return cfg.drive.enabled


def run(cfg, inputs: dict, out, ctx) -> None:
    """:func:`run_drive` on the run's classifiers, heads, threshold and latencies."""
    run_drive(str(out), features_dir=str(inputs["extract"]), predictions_dir=str(inputs["fuse"]),
              latency_dir=str(inputs["latency"]), ground_run=str(inputs["train_ground"]),
              aerial_run=str(inputs["train_aerial"]), fusion_cfg=cfg.fusion, world_cfg=cfg.world,
              drive_cfg=cfg.drive, latency_cfg=cfg.latency, seed=cfg.seed, threshold_dir=str(inputs["threshold"]),
              log=ctx.log)


__all__ = ["DRIVE_FILE", "CoursePlan", "drive_course", "env_fields", "fit_combos", "plan_courses", "policy_rows", "reference_rows",
           "run_drive"]
