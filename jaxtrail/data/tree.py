"""Walking a real-data source folder: links that leave it, dangling links, stray files.

Both real-data layouts (``jaxtrail.data.folder``, ``jaxtrail.data.idsia``) list their
folders through :class:`SourceTree`, which

* refuses a symbolic link whose target is outside the source folder (``manual_dir``),
  naming the link and its target, unless ``follow_external_links`` is set: a folder
  from elsewhere should not make the build read files it does not hold;
* refuses a dangling symbolic link, naming it ("dangling symlink"), instead of
  skipping it: the file it stood for would be lost without a word;
* skips stray files that file managers and operating systems leave in image folders
  (``Thumbs.db``, ``desktop.ini``, ``.DS_Store``, and any hidden entry, whose name starts
  with a dot) and counts them, so that the build summary can say how many it skipped
  (docs/DATA.md, what the build reads from a source folder).
"""

from __future__ import annotations

import os
from pathlib import Path

# Names (lower case) of files that operating systems and file managers leave behind.
STRAY_NAMES = frozenset(["thumbs.db", "ehthumbs.db", "desktop.ini", ".ds_store"])


def is_stray(name: str) -> bool:
    """True for a hidden entry (``.name``) or an OS/file-manager leftover (:data:`STRAY_NAMES`)."""
    return name.startswith(".") or name.lower() in STRAY_NAMES


class SourceTree:
    """Lists the folders of one source tree, checking links and counting skipped entries.

    Args:
      root: the source folder (``manual_dir``).
      follow_external_links: read links whose target is outside ``root``.

    Attributes:
      skipped: the stray entries skipped so far (paths under ``root``), in listing order.
    """

    def __init__(self, root: str | os.PathLike, follow_external_links: bool = False):
        self.root = Path(root)
        self.real_root = self.root.resolve()
        self.follow_external_links = bool(follow_external_links)
        self.skipped: list[Path] = []

    def check(self, path: Path) -> Path:
        """Returns ``path`` if it is no link, or a link allowed here; raises ``ValueError`` else."""
        if not path.is_symlink():
            return path
        target = Path(os.path.realpath(path))
        if not target.exists():
            raise ValueError(f"{path}: dangling symlink (-> {os.readlink(path)}; its target does not exist)")
        if not self.follow_external_links and not target.is_relative_to(self.real_root):
            raise ValueError(
                f"{path}: symlink leaves the source folder {self.real_root} (-> {target}); "
                "pass follow_external_links=True (--follow-external-links) to read it"
            )
        return path

    def entries(self, folder: Path, key=None) -> list[Path]:
        """The entries of ``folder``, sorted (by ``key``, else by name), strays skipped and counted.

        Every returned entry has passed :meth:`check`.
        """
        found = []
        for path in sorted(folder.iterdir(), key=key or (lambda p: p.name)):
            if is_stray(path.name):
                self.skipped.append(path)
                continue
            found.append(self.check(path))
        return found

    def skipped_summary(self, limit: int = 10) -> dict:
        """``{"skipped_files": count, "skipped_examples": [first paths relative to root]}``."""
        names = []
        for path in self.skipped[:limit]:
            try:
                names.append(path.relative_to(self.root).as_posix())
            except ValueError:
                names.append(str(path))
        return {"skipped_files": len(self.skipped), "skipped_examples": names}
