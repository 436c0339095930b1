"""The 3DSSG subset vocabularies: classes.txt (160) and relationships.txt (27, line 0 = none)."""
from __future__ import annotations

import functools
import os
from pathlib import Path

from oar_data.errors import VocabularyError
from oar_data.layout import CLASSES_TXT, RELATIONSHIPS_TXT
from oar_data.ssg import read_text_lines
from oar_data.types import DIRECTIONAL, Vocabulary

N_CLASSES = 160
N_RELATIONSHIPS = 27  # including `none` at line 0
N_PREDICATES = N_RELATIONSHIPS - 1  # multi-hot columns
BUNDLED = Path(__file__).parent / "vocab"


def read_names(path: str | os.PathLike, expected: int) -> tuple[str, ...]:
    """One name per line (UTF-8), ``expected`` lines; the line index is the id."""
    path = Path(path)
    lines = read_text_lines(path, VocabularyError, "a vocabulary file with one name per line")
    names = tuple(name for _, name in lines)
    if len(names) != expected:
        raise VocabularyError(path, f"{len(names)} names", f"{expected} names, one per line")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise VocabularyError(path, f"duplicate names {dup}", "unique names")
    return names


def read_vocabulary(ssg_dir: str | os.PathLike) -> Vocabulary:
    """Read ``classes.txt`` and ``relationships.txt`` from a 3DSSG_subset folder."""
    ssg_dir = Path(ssg_dir)
    classes = read_names(ssg_dir / CLASSES_TXT, N_CLASSES)
    rels = read_names(ssg_dir / RELATIONSHIPS_TXT, N_RELATIONSHIPS)
    if rels[0] != "none":
        raise VocabularyError(ssg_dir / RELATIONSHIPS_TXT, f"line 0 is {rels[0]!r}", "'none' on line 0")
    missing = [d for d in DIRECTIONAL if d not in rels]
    if missing:
        raise VocabularyError(ssg_dir / RELATIONSHIPS_TXT, f"missing {missing}", "the directional predicates")
    return Vocabulary(classes=classes, relationships=rels)


@functools.lru_cache(maxsize=1)
def bundled_vocabulary() -> Vocabulary:
    """The real vocabularies shipped with the package (copied from the 3DSSG subset)."""
    return read_vocabulary(BUNDLED)
