"""Which of the repository's files a folder path passes through when an `oar` command runs: how far a reader
follows, say, the shards path of `oar evaluate` before it is opened.

    python bench/tools/path_trace.py --value SHARDS -- evaluate --checkpoint RUN/best.pt --shards SHARDS

Runs the command in this process (``cli.main``) under a profile hook. Every call of a function defined in the
repository whose arguments hold the value (the string or a Path of it, or a config, options dict or object
holding it) is recorded, by file, in order. It prints
the files in the order the value first reaches them, and the climbs back up: calls by which a file of a lower
layer (``rank``) hands the value to a file of a higher one, which a reader following it has to climb back to.
The figures depend on the command's options, not on the data: run the same command on two checkouts to compare.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def holds(value, wanted: set, depth: int = 1) -> bool:
    """The value itself, or (``depth`` levels down) a field of a dataclass (a stage's config), a value of a dict
    (a command's options) or an attribute of an object (a ShardSet) that holds it."""
    try:
        if isinstance(value, (str, Path)):
            return str(value) in wanted
        if depth == 0 or isinstance(value, type):
            return False
        if isinstance(value, dict):
            inner = value.values()
        elif dataclasses.is_dataclass(value):
            inner = (getattr(value, f.name, None) for f in dataclasses.fields(value))
        else:
            inner = getattr(value, "__dict__", {}).values()
        return any(holds(v, wanted, depth - 1) for v in inner)
    except Exception:  # an object whose inspection raises holds nothing we look for
        return False


def rank(rel: str) -> int:
    """How low a file sits: cli.py 0, a stage (pipelines/*.py) 1, a stage's helper (pipelines/*/) 2, the model,
    evaluation and generator packages 3, oar_data 4 (docs/architecture.md); bench and others 0."""
    parts = rel.split("/")
    if parts[0] == "pipelines":
        return 1 if len(parts) == 2 else 2
    return {"oar_eval": 3, "oar_model": 3, "oar_samplegen": 3, "oar_data": 4}.get(parts[0], 0)


def trace(command: list[str], value: str, root: Path = ROOT, depth: int = 1) -> tuple[list[str], list[tuple[str, str]]]:
    """(the repository files, relative to ``root``, whose called functions received ``value``, in call order with
    consecutive repeats collapsed; the calls that carried it from a lower file to a higher one, as (caller,
    callee), each once). ``depth`` 0: only arguments that are the value itself; 1: also one level inside."""
    wanted = {value, str(Path(value)), str(Path(value).resolve())}
    prefix = str(root.resolve()) + "/"
    seen: list[str] = []
    up: dict[tuple[str, str], None] = {}

    def hook(frame, event, arg):
        if event != "call":
            return
        name = frame.f_code.co_filename
        if not name.startswith(prefix) or "/.venv/" in name:
            return
        if any(holds(v, wanted, depth) for v in frame.f_locals.values()):
            rel = name[len(prefix):]
            if not seen or seen[-1] != rel:
                seen.append(rel)
            caller = frame.f_back.f_code.co_filename if frame.f_back else ""
            if caller.startswith(prefix) and rank(caller[len(prefix):]) > rank(rel):
                up[(caller[len(prefix):], rel)] = None

    sys.path.insert(0, str(root))
    import cli

    sys.setprofile(hook)
    try:
        cli.main.main(args=command, standalone_mode=False)
    finally:
        sys.setprofile(None)
    return seen, list(up)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--value", required=True, help="The path to follow, as given to the command.")
    ap.add_argument("--root", default=str(ROOT), help="The checkout whose cli.py runs (default: this one).")
    ap.add_argument("--depth", type=int, default=1, choices=(0, 1),
                    help="0: only arguments that are the path itself; 1: also configs, dicts and objects holding it.")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="-- then the oar command and its options")
    args = ap.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    order, up = trace(command, args.value, Path(args.root), args.depth)
    files = list(dict.fromkeys(order))
    print("files, in the order the value reaches them:\n" + "\n".join(f"  {f}" for f in files))
    print("climbs back up (a lower file hands it to a higher one):\n" + "\n".join(f"  {a} -> {b}" for a, b in up))
    print(f"{len(files)} files, {len(up)} climbs back up ({' '.join(command[:1])})")
    return {"files": files, "climbs_back_up": up}


if __name__ == "__main__":
    main()
