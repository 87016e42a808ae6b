"""A thin orbax-checkpoint wrapper: per-epoch training states and final parameters.

Orbax writes each checkpoint into a temporary directory and renames it when
complete, so a run killed mid-write never leaves a half checkpoint behind.
Pytrees are stored as nested dicts of arrays (``flax.serialization``) and
restored onto a template with the expected structure, so NamedTuples (optax
states, :class:`jaxtrail.train.TrainState`) come back as what they were.
"""

from __future__ import annotations

import os

import flax.serialization
import jax
import numpy as np
import orbax.checkpoint as ocp


def _to_tree(pytree):
    return flax.serialization.to_state_dict(pytree)


def _abstract(tree):
    return jax.tree_util.tree_map(lambda leaf: jax.ShapeDtypeStruct(np.shape(leaf), leaf.dtype), tree)


def _check_template(restored, template_tree, where):
    want = jax.tree_util.tree_structure(template_tree)
    got = jax.tree_util.tree_structure(restored)
    if want != got:
        raise ValueError(f"{where}: checkpoint structure does not match the model/optimizer being restored")


class CheckpointDir:
    """Numbered checkpoints of a pytree in ``directory`` (steps = epochs done).

    Args:
      directory: created if missing.
      max_to_keep: how many of the most recent checkpoints to keep.
    """

    def __init__(self, directory: str | os.PathLike, max_to_keep: int = 2):
        self.directory = os.path.abspath(os.fspath(directory))
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep, create=True, enable_async_checkpointing=False
        )
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    def latest_step(self) -> int | None:
        """The largest saved step, or ``None`` when there is none."""
        return self._manager.latest_step()

    def all_steps(self) -> list[int]:
        return sorted(self._manager.all_steps())

    def save(self, step: int, pytree) -> None:
        """Saves ``pytree`` as ``step`` (synchronously; atomic on completion)."""
        self._manager.save(int(step), args=ocp.args.StandardSave(_to_tree(pytree)), force=True)
        self._manager.wait_until_finished()

    def restore(self, step: int, template):
        """Restores ``step`` onto ``template`` (same structure, shapes and dtypes).

        Raises:
          ValueError: when the checkpoint does not fit the template.
        """
        template_tree = _to_tree(template)
        try:
            restored = self._manager.restore(int(step), args=ocp.args.StandardRestore(_abstract(template_tree)))
        except (ValueError, KeyError) as err:
            raise ValueError(f"{self.directory}: cannot restore step {step}: {err}") from err
        _check_template(restored, template_tree, f"{self.directory} step {step}")
        return flax.serialization.from_state_dict(template, restored)

    def close(self) -> None:
        self._manager.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def save_pytree(path: str | os.PathLike, pytree) -> None:
    """Writes one pytree (e.g. final parameters) to ``path`` (replacing it atomically)."""
    path = os.path.abspath(os.fspath(path))
    with ocp.StandardCheckpointer() as checkpointer:
        checkpointer.save(path, _to_tree(pytree), force=True)
        checkpointer.wait_until_finished()


def load_pytree(path: str | os.PathLike, template):
    """Reads a pytree written by :func:`save_pytree` onto ``template``.

    Raises:
      FileNotFoundError: when ``path`` does not exist.
      ValueError: when the stored tree does not fit ``template``.
    """
    path = os.path.abspath(os.fspath(path))
    if not os.path.isdir(path):
        raise FileNotFoundError(f"no checkpoint at {path}")
    template_tree = _to_tree(template)
    with ocp.StandardCheckpointer() as checkpointer:
        try:
            restored = checkpointer.restore(path, _abstract(template_tree))
        except (ValueError, KeyError) as err:
            raise ValueError(f"{path}: stored parameters do not fit the model: {err}") from err
    _check_template(restored, template_tree, path)
    return flax.serialization.from_state_dict(template, restored)
