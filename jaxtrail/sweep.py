"""Sweeps: a grid of hyperparameters x seeds of one head, fitted and surfaced in one call.

``sweep(head, key, train_views, train_labels, test_views, test_labels, grid={"C": [...],
"gamma": [...]}, seeds=5, ground_probs=..., ...)`` fits every member (grid point x seed),
predicts the test split and computes the accuracy/threshold surface and Theorem 1's
fields (:class:`jaxtrail.surface.Surface`) of every member, inside one jitted function:
``jit(vmap(fit, predict) -> surface)`` over the member axis.

Hyperparameters are traced arrays: every head's grid is built the same way (the head's
``default_hparams()`` with the swept fields replaced by ``[K]`` arrays and the others
broadcast), so a new value never recompiles; a new number of members or new shapes do.
Each member's convergence (:class:`jaxtrail.fusion.head.Convergence`) comes back with
it, and a warning names the members whose solver stopped at its step cap.

A head whose fit ignores the key (``Head.uses_key`` False, the SVM) is deterministic: its
seeds would be bit-identical fits, so it gets one member per grid point whatever ``seeds``
asks (:attr:`Members.deterministic`; :attr:`Members.seeds_requested` keeps the request).

Where several devices exist, the member axis is split over a 1-D mesh of all of them
(``jax.sharding``; members are padded to a multiple of the device count); the results
equal the unsharded ones. On several hosts, ``jax.distributed.initialize()`` on every
host before the call makes ``jax.devices()`` span them and the same call shards over all.

The persistent compilation cache saves the compile of a repeated sweep across processes:
``jax.config.update("jax_compilation_cache_dir", "/some/dir")`` before the first call.
"""

from __future__ import annotations

import itertools
import logging
import time
from functools import partial
from typing import Any, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxtrail import analysis, specs, surface
from jaxtrail.checks import check_compiled_fits, check_range
from jaxtrail.fusion._common import check_inputs, first_argmax
from jaxtrail.fusion.head import Convergence, Head

_log = logging.getLogger(__name__)
_MEMBERS = "members"


class Members(NamedTuple):
    """The members of a sweep: every grid point x seed, grid points outer.

    Attributes:
      names: the swept hyperparameter names, in grid order.
      values: ``{name: Float[np.ndarray, "K"]}`` each member's value.
      seed: ``Int[np.ndarray, "K"]`` each member's seed index (0..seeds-1).
      hparams: the head's hparams NamedTuple with ``[K]`` arrays in every field.
      keys: ``[K]`` PRNG keys (member ``i`` uses ``split(key, seeds)[seed[i]]``).
      deterministic: the head's fit ignores the key, so every grid point is one fit
        (one seed, ``seed`` all 0), whatever was asked for.
      seeds_requested: the seeds per grid point asked for.
    """

    names: tuple[str, ...]
    values: dict
    seed: np.ndarray
    hparams: Any
    keys: jax.Array
    deterministic: bool = False
    seeds_requested: int = 1

    @property
    def size(self) -> int:
        return int(self.seed.shape[0])


class SweepResult(NamedTuple):
    """What :func:`sweep` returns.

    Attributes:
      head: the head's name.
      members: :class:`Members`.
      scores: ``Float[np.ndarray, "K m 3"]`` test scores of every member.
      pred: ``Int[np.ndarray, "K m"]`` their decisions.
      surface: :class:`jaxtrail.surface.Surface` with a leading member axis ``K``.
      convergence: :class:`~jaxtrail.fusion.head.Convergence` of ``[K]`` arrays.
      thresholds: ``Float[np.ndarray, "T"]``.
      seconds: wall seconds of the compiled call (compilation excluded).
      compile_seconds: seconds spent compiling it.

    :attr:`deterministic`: the head's fit ignores the seed, one member (fit) per grid point.
    """

    head: str
    members: Members
    scores: np.ndarray
    pred: np.ndarray
    surface: surface.Surface
    convergence: Convergence
    thresholds: np.ndarray
    seconds: float
    compile_seconds: float

    @property
    def deterministic(self) -> bool:
        """The head's fit ignores the seed: every grid point is one fit (:class:`Members`)."""
        return bool(self.members.deterministic)

    def not_converged(self) -> list[int]:
        """Indices of the members whose solver did not converge (it stopped at its cap)."""
        return [int(i) for i in np.flatnonzero(~np.asarray(self.convergence.converged))]

    def rows(self) -> list[dict]:
        """A tidy table: one row per member x threshold x limited-view subset.

        Columns: ``member``, ``seed``, each swept name, ``threshold``, ``locations`` (the
        limited-view locations added to the basic set), ``accuracy``, ``fusion_rate``
        (the papers' mu), ``ground_accuracy``, ``steps``, ``residual``, ``converged``,
        ``deterministic`` (the head ignores the seed: the member is its grid point's one fit).
        """
        accuracy = np.asarray(self.surface.accuracy)  # [K, T, L+1]
        mu = np.asarray(self.surface.fusion_rate)  # [T, L+1]
        ground = np.asarray(self.surface.ground_accuracy)  # [L+1]
        conv = {k: np.asarray(v) for k, v in self.convergence._asdict().items()}
        rows = []
        for i in range(self.members.size):
            member = {"member": i, "seed": int(self.members.seed[i]),
                      **{n: float(self.members.values[n][i]) for n in self.members.names},
                      "steps": int(conv["steps"][i]), "residual": float(conv["residual"][i]),
                      "converged": bool(conv["converged"][i]), "deterministic": self.deterministic}
            for t, threshold in enumerate(self.thresholds):
                for k in range(accuracy.shape[-1]):
                    rows.append({**member, "threshold": float(threshold), "locations": k,
                                 "accuracy": float(accuracy[i, t, k]), "fusion_rate": float(mu[t, k]),
                                 "ground_accuracy": float(ground[k])})
        return rows

    def to_dataframe(self):
        """:meth:`rows` as a ``pandas.DataFrame`` (pandas: the ``frames`` extra,
        ``pip install "jaxtrail[frames]"``), one column per field, in :meth:`rows`' order."""
        try:
            import pandas
        except ImportError as err:
            raise ImportError("SweepResult.to_dataframe needs pandas: pip install \"jaxtrail[frames]\" "
                              "(or pandas); SweepResult.rows() gives the same table as a list of dicts") from err
        return pandas.DataFrame.from_records(self.rows())

    def best(self, locations: int = 0) -> np.ndarray:
        """``[K]`` each member's accuracy at its best threshold, on the basic set plus
        ``locations`` limited-view locations."""
        return np.asarray(self.surface.accuracy)[:, :, locations].max(axis=1)


def members(head: Head, key, grid: Mapping[str, Sequence[float]] | None = None, seeds: int = 1) -> Members:
    """The members of a sweep: the Cartesian product of ``grid`` x ``seeds`` seeds.

    Args:
      head: the head whose ``default_hparams()`` fills the fields not swept. One whose fit
        ignores the key (``uses_key`` False) gets one seed per grid point, whatever ``seeds``
        asks: its seeds' fits would be bit-identical (``Members.deterministic``).
      key: root PRNG key; seed ``s`` of every grid point uses ``split(key, seeds)[s]``.
      grid: ``{hparam name: values}``; ``None`` or empty sweeps seeds only.
      seeds: seeds per grid point (>= 1).

    Raises:
      ValueError: an unknown hyperparameter (naming it and the head's), an empty list
        of values, a value outside the hyperparameter's range (``jaxtrail.specs.HPARAM_RANGES``,
        e.g. ``C <= 0``), or ``seeds < 1``.
    """
    if isinstance(seeds, bool) or int(seeds) != seeds or seeds < 1:
        raise ValueError(f"seeds: expected an int >= 1, got {seeds!r}")
    requested, deterministic = int(seeds), not head.uses_key
    seeds = 1 if deterministic else requested
    base = head.default_hparams()
    fields = type(base)._fields
    grid = dict(grid or {})
    unknown = [name for name in grid if name not in fields]
    if unknown:
        raise ValueError(f"grid: {head.name} has no hyperparameter {unknown}; it has {list(fields)}")
    names = tuple(grid)
    values = []
    for name in names:
        column = np.atleast_1d(np.asarray(grid[name], np.float64))
        if column.ndim != 1 or column.size == 0:
            raise ValueError(f"grid: {name!r} needs a non-empty list of numbers, got {grid[name]!r}")
        if not np.all(np.isfinite(column)):
            raise ValueError(f"grid: {name!r} holds NaN or inf")
        allowed = specs.HPARAM_RANGES.get(head.name, {}).get(name)
        for v in column if allowed is not None else ():  # a whole float is the integer it names
            check_range(int(v) if allowed.integer and float(v).is_integer() else float(v), allowed,
                        f"grid: {head.name} {name}")
        values.append(column)
    points = list(itertools.product(*values)) or [()]
    k = len(points) * int(seeds)
    seed = np.tile(np.arange(int(seeds)), len(points))
    table = {name: np.repeat(np.asarray([p[j] for p in points]), int(seeds)) for j, name in enumerate(names)}
    hparams = type(base)(**{
        f: jnp.asarray(table[f], jnp.asarray(getattr(base, f)).dtype) if f in table
        else jnp.broadcast_to(jnp.asarray(getattr(base, f)), (k,))
        for f in fields
    })
    keys = jax.random.split(key, int(seeds))[jnp.asarray(seed)]
    return Members(names=names, values=table, seed=seed, hparams=hparams, keys=keys, deterministic=deterministic,
                   seeds_requested=requested)


def fit_and_score(head: Head, keys, hparams, train_views, train_labels, test_views, confidence, ground_pred, label,
                  limited_location, thresholds, n_locations: int):
    """The sweep's kernel, pure: every member fitted, its test predictions, and their surface.

    It runs inside the caller's ``jit``, ``vmap`` and shardings (:func:`sweep` is the checked
    entry point that builds the members, validates the data on the host, refuses a call whose
    buffers cannot fit, and reports convergence). ``head`` and ``n_locations`` are static.

    Args:
      head: a :class:`~jaxtrail.fusion.head.Head`.
      keys: ``[K]`` the members' keys; ``hparams``: the head's hparams with a leading ``K``
        on every leaf (:func:`members` builds both).
      train_views, train_labels: the training inputs (a tuple of ``[n, d_v]``) and ``[n]`` ids.
      test_views: a tuple of ``[m, d_v]``.
      confidence, ground_pred, label, limited_location: ``[m]`` the ground confidence and
        decision, the true class, and -1 or the limited-view location of each test sample.
      thresholds: ``[T]`` gate thresholds.
      n_locations: L (a Python int).

    Returns:
      ``(scores [K, m, 3], pred [K, m], Surface with leading K, Convergence with leading K)``.
    """

    def one(key, hp):
        params, info = head.fit_with_info(key, train_views, train_labels, hp)
        return head.predict(params, test_views), head.convergence(info, hp)

    scores, convergence = jax.vmap(one)(keys, hparams)
    pred = first_argmax(scores)
    result = surface._surface_fields(confidence, ground_pred, pred, label, limited_location, thresholds, n_locations)
    return scores, pred, result, convergence


_sweep_call = partial(jax.jit, static_argnames=("head", "n_locations"))(fit_and_score)


def _shard_members(keys, hparams):
    """Pads the member axis to a multiple of the devices and splits it over a 1-D mesh."""
    k, n_devices = int(keys.shape[0]), jax.device_count()
    padded = -(-k // n_devices) * n_devices
    pad = lambda x: jnp.concatenate([x, jnp.broadcast_to(x[:1], (padded - k,) + x.shape[1:])], axis=0)
    keys, hparams = pad(keys), jax.tree.map(pad, hparams)
    sharding = NamedSharding(Mesh(np.asarray(jax.devices()), (_MEMBERS,)), PartitionSpec(_MEMBERS))
    return jax.device_put(keys, sharding), jax.device_put(hparams, sharding)


def sweep(head: Head, key, train_views, train_labels, test_views, test_labels, *,
          ground_probs, grid: Mapping[str, Sequence[float]] | None = None, seeds: int = 1,
          thresholds=None, limited_location=None, n_locations: int = 0, shard: bool | None = None,
          clock=time.perf_counter) -> SweepResult:
    """Fits every (grid point x seed) member of ``head``, predicts, and surfaces, in one call.

    Args:
      head: a :class:`~jaxtrail.fusion.head.Head` (its static options bound).
      key: root PRNG key (see :func:`members`).
      train_views: tuple of per-view ``[n, d_v]`` arrays the heads train on.
      train_labels: ``[n]`` class ids.
      test_views: tuple of per-view ``[m, d_v]`` arrays to predict.
      test_labels: ``[m]`` class ids.
      ground_probs: ``[m, 3]`` the ground classifier's probabilities on the test split
        (the gate's confidence and the ground decision).
      grid: ``{hparam name: values}`` (e.g. ``{"C": [1, 10], "gamma": [0.005, 0.05]}``).
      seeds: seeds per grid point (one for a head whose fit ignores the key: :func:`members`).
      thresholds: gate thresholds ``[T]`` (a scalar is one threshold; ``None``: 0, 0.01, ..., 1).
      limited_location: ``[m]`` -1 for a basic test sample, else its limited-view location
        0..L-1 (``None``: every sample basic); see
        :func:`jaxtrail.surface.limited_location_index`.
      n_locations: L.
      shard: split the members over every device (``None``: when there are several).
      clock: timer.

    Returns:
      A :class:`SweepResult`. A warning (logger ``jaxtrail.sweep``) names the members
      that did not converge.

    Raises:
      ValueError: bad views, labels, grid or surface arguments, naming the argument.
    """
    train_views, train_labels = check_inputs(train_views, train_labels, where="train_views")
    test_views, test_labels = check_inputs(test_views, test_labels, where="test_views")
    widths = ([v.shape[1] for v in train_views], [v.shape[1] for v in test_views])
    if widths[0] != widths[1]:
        raise ValueError(f"test_views: view widths {widths[1]} differ from train_views' {widths[0]}")
    m = int(test_labels.shape[0])
    ground_probs = np.asarray(ground_probs, np.float32)
    if ground_probs.shape != (m, 3):
        raise ValueError(f"ground_probs: expected shape ({m}, 3) (one row per test sample), got {ground_probs.shape}")
    thresholds = analysis.DEFAULT_THRESHOLDS if thresholds is None else np.atleast_1d(np.asarray(thresholds))
    if limited_location is None:
        limited_location = np.full(m, -1, np.int32)
    confidence = ground_probs.max(axis=1)
    ground_pred = np.argmax(ground_probs, axis=1).astype(np.int32)
    confidence, ground_pred, _, label, limited_location, thresholds = surface._validate(
        confidence, ground_pred, np.zeros((1, m), np.int32), np.asarray(test_labels), limited_location,
        thresholds, n_locations)
    group = members(head, key, grid, seeds)
    keys, hparams = group.keys, group.hparams
    if shard is None:
        shard = jax.device_count() > 1
    if shard:
        keys, hparams = _shard_members(keys, hparams)
    args = (keys, hparams, tuple(jnp.asarray(v) for v in train_views), jnp.asarray(train_labels, jnp.int32),
            tuple(jnp.asarray(v) for v in test_views), jnp.asarray(confidence, jnp.float32),
            jnp.asarray(ground_pred, jnp.int32), jnp.asarray(label, jnp.int32),
            jnp.asarray(limited_location, jnp.int32), jnp.asarray(thresholds, jnp.float32))
    start = clock()
    compiled = _sweep_call.lower(head, *args, n_locations=int(n_locations)).compile()
    compile_seconds = clock() - start
    # Refused before it runs where the members' buffers cannot fit (one device's share of them).
    per_device = -(-group.size // jax.device_count()) if shard else group.size
    check_compiled_fits(compiled, per_device, "members (grid points x seeds)", "member")
    start = clock()
    scores, pred, result, convergence = jax.block_until_ready(compiled(*args))
    seconds = clock() - start
    k = group.size
    cut = lambda x: np.asarray(x)[:k]
    result = result._replace(**{f: getattr(result, f)[:k] for f in surface._BATCHED_FIELDS})
    out = SweepResult(head=head.name, members=group, scores=cut(scores), pred=cut(pred), surface=result,
                      convergence=Convergence(*(cut(v) for v in convergence)),
                      thresholds=np.asarray(thresholds), seconds=seconds, compile_seconds=compile_seconds)
    stuck = out.not_converged()
    if stuck:
        described = ", ".join(_describe(group, i, out.convergence) for i in stuck[:10])
        _log.warning(f"sweep: {len(stuck)} of {k} {head.name} member(s) did not converge "
                     f"(their solver stopped at its step or round cap): {described}{' ...' if len(stuck) > 10 else ''}")
    return out


def _describe(group: Members, i: int, convergence: Convergence) -> str:
    point = ", ".join(f"{n}={group.values[n][i]:g}" for n in group.names)
    which = "one fit" if group.deterministic else f"seed {group.seed[i]}"
    return (f"#{i} ({point + ', ' if point else ''}{which}: {int(convergence.steps[i])} steps, "
            f"residual {float(convergence.residual[i]):.3g})")


def parse_grid(items: Sequence[str]) -> dict[str, list[float]]:
    """``["C=1,10,100", "gamma=0.005,0.05"]`` -> ``{"C": [1.0, 10.0, 100.0], "gamma": [...]}``.

    Raises:
      ValueError: an item without ``=``, an empty or non-numeric value, naming the item.
    """
    grid = {}
    for item in items:
        name, eq, text = item.partition("=")
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            values = []
        if not eq or not name.strip() or not values:
            raise ValueError(f"--grid: expected NAME=V1,V2,... (e.g. C=1,10), got {item!r}")
        if name.strip() in grid:
            raise ValueError(f"--grid: {name.strip()!r} given twice")
        grid[name.strip()] = values
    return grid


__all__ = ["Members", "SweepResult", "fit_and_score", "members", "parse_grid", "sweep"]


