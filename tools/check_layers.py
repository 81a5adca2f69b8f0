#!/usr/bin/env python3
"""Checks the layers of the library (docs/design.md, "Layers").

Reads the #include lines of include/qshape/<layer>/ and src/<layer>/ and
fails if a file includes one of a higher layer (unless it is listed below with
its reason), or if a header of the layers below io reaches HDF5 or toml++,
directly or through other headers. Prints every upward include it allows.
  tools/check_layers.py [REPO]
"""
import pathlib
import re
import sys

LAYERS = ["core", "kernels", "envs", "nn", "transfer", "agents", "io", "bench", "experiment", "cli"]
IO_FREE = LAYERS[:LAYERS.index("io")]  # headers that must not reach HDF5 or toml++
# Upward includes that stay, each with its reason: (file, included) -> reason.
ALLOWED_UP = {}
INCLUDE = re.compile(r'^\s*#\s*include\s*([<"])([^>"]+)[>"]', re.M)


def layer_of(path, root):
    parts = path.relative_to(root).parts
    if parts[0] == "include":
        return parts[2]
    return parts[1]


def main():
    root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else pathlib.Path(__file__).resolve().parent.parent)
    files = {}
    for layer in LAYERS:
        for base in (root / "include" / "qshape" / layer, root / "src" / layer):
            for f in sorted(base.glob("*.[ch]pp")) if base.is_dir() else []:
                files[f] = layer
    if not files:
        sys.exit(f"check_layers: no sources under {root}/include/qshape or {root}/src")

    def resolve(f, quote, target):
        candidates = [root / "include" / target, root / "src" / target] if quote == '"' else []
        if quote == '"':
            candidates.append(f.parent / target)
        return next((c for c in candidates if c in files), None)

    edges = {f: [] for f in files}
    system = {f: set() for f in files}
    for f in files:
        for quote, target in INCLUDE.findall(f.read_text()):
            to = resolve(f, quote, target)
            if to is not None:
                edges[f].append(to)
            elif target == "hdf5.h" or target.startswith("toml++/"):
                system[f].add(target)

    errors, allowed = [], []
    for f, targets in edges.items():
        for to in targets:
            if LAYERS.index(files[to]) > LAYERS.index(files[f]):
                key = (str(f.relative_to(root)), str(to.relative_to(root)))
                (allowed if key in ALLOWED_UP else errors).append(
                    f"{key[0]} ({files[f]}) includes {key[1]} ({files[to]})"
                    + (f": {ALLOWED_UP[key]}" if key in ALLOWED_UP else ", a higher layer"))

    def reaches(f, seen):
        found = set(system[f])
        for to in edges[f]:
            if to.suffix == ".hpp" and to not in seen:
                seen.add(to)
                found |= reaches(to, seen)
        return found

    for f, layer in files.items():
        if f.suffix == ".hpp" and layer in IO_FREE:
            io = reaches(f, {f})
            if io:
                errors.append(f"{f.relative_to(root)} ({layer}) reaches {', '.join(sorted(io))}: IO belongs in io/")

    for line in allowed:
        print("allowed:", line)
    print(f"check_layers: {len(files)} files, {sum(map(len, edges.values()))} includes, "
          f"{len(allowed)} allowed upward, {len(errors)} errors")
    for line in errors:
        print("error:", line)
    sys.exit(1 if errors else 0)


if __name__ == "__main__":
    main()
