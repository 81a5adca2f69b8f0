#!/usr/bin/env python3
"""Crafts broken inputs for qshape's reading commands from small valid files.

    make_corpus.py --run RUN.h5 --z Z.h5 --results RESULTS.h5 --grid GRID.toml --out DIR

writes DIR/<kind>/<entry> for each kind of input (run, z, results, grid) and
prints one line per entry: "<kind> <path>". Byte-level entries (truncated at
several sizes, random bytes, empty, a directory, another kind's file) need
only Python; dataset-level ones (a deleted or re-typed dataset, NaN and inf
in weights and Z) need h5py and numpy and are left out without them.
Every entry must be refused by every command that reads its kind with a
clean error (tests/test_robustness.cpp, Corpus).
"""
import argparse
import os
import random
import shutil
import sys


def write(path, data):
    with open(path, "wb") as f:
        f.write(data)


def byte_entries(kind, valid, others, out, rng):
    data = open(valid, "rb").read()
    entries = []
    for size in sorted({1, 8, 96, 512, 2048, len(data) // 2, len(data) - 1}):
        if 0 < size < len(data):
            entries.append((f"truncated_{size}", data[:size]))
    entries.append(("empty", b""))
    for n in (16, 4096):
        entries.append((f"random_{n}", bytes(rng.randrange(256) for _ in range(n))))
    # An HDF5 signature followed by noise.
    entries.append(("signature_then_noise", data[:8] + bytes(rng.randrange(256) for _ in range(2048))))
    # Noise over the superblock and root group of a valid file (noise in raw
    # data would only change values: HDF5 stores no checksums of those).
    header = bytearray(data)
    for i in range(8, min(len(header), 1024)):
        header[i] = rng.randrange(256)
    entries.append(("noise_in_the_header", bytes(header)))
    paths = []
    for name, content in entries:
        path = os.path.join(out, name)
        write(path, content)
        paths.append(path)
    directory = os.path.join(out, "a_directory")
    os.makedirs(directory, exist_ok=True)
    paths.append(directory)
    for other_kind, other in others:
        path = os.path.join(out, f"a_{other_kind}_file")
        shutil.copyfile(other, path)
        paths.append(path)
    return paths


def h5_entries(kind, valid, out):
    try:
        import h5py
        import numpy as np
    except ImportError:
        return []
    paths = []

    def edited(name, edit):
        path = os.path.join(out, name)
        shutil.copyfile(valid, path)
        with h5py.File(path, "r+") as f:
            edit(f)
        paths.append(path)

    def set_value(f, name, value):
        d = f[name]
        a = d[()].copy()
        a.flat[0] = value
        d[...] = a

    def retype(f, name, dtype):
        a = f[name][()]
        del f[name]
        f[name] = a.astype(dtype)

    if kind == "run":
        weight = "model/q_network/layer_0/weight"
        edited("deleted_weight", lambda f: f.__delitem__(weight))
        edited("weight_as_float64", lambda f: retype(f, weight, np.float64))
        edited("weight_as_int32", lambda f: retype(f, weight, np.int32))
        edited("weight_transposed", lambda f: (lambda a: (f.__delitem__(weight), f.create_dataset(weight, data=a.T)))(f[weight][()]))
        edited("nan_in_weight", lambda f: set_value(f, weight, np.nan))
        edited("inf_in_bias", lambda f: set_value(f, "model/q_network/layer_1/bias", np.inf))
        edited("huge_layer_sizes", lambda f: f["model/q_network"].attrs.__setitem__("layer_sizes", np.array([6, 1 << 30, 3], dtype=np.int64)))
        edited("deleted_model", lambda f: f.__delitem__("model"))
    elif kind == "z":
        edited("deleted_embeddings", lambda f: f.__delitem__("z/embeddings"))
        edited("embeddings_as_float64", lambda f: retype(f, "z/embeddings", np.float64))
        edited("nan_in_embeddings", lambda f: set_value(f, "z/embeddings", np.nan))
        edited("inf_in_values", lambda f: set_value(f, "z/values", -np.inf))
        edited("nan_in_values", lambda f: set_value(f, "z/values", np.nan))
    elif kind == "results":
        edited("deleted_runs", lambda f: f.__delitem__("runs"))
        edited("no_format", lambda f: f.attrs.__delitem__("qshape_format"))
        edited("retyped_curve", lambda f: retype(f, "runs/0/curves/train/episode_return", np.int8))
    return paths


def grid_entries(valid, out, rng):
    text = open(valid, encoding="utf-8").read()
    entries = {
        "unclosed_table": text.replace("[grid]", "[grid", 1),
        "nul_in_cell_name": text.replace("[[cell]]", '[[cell]]\nname = "a\\u0000b"', 1),
        "binary": bytes(rng.randrange(256) for _ in range(512)),
        "seeds_negative": text.replace("seeds = 1", "seeds = -1", 1),
        "seeds_huge": text.replace("seeds = 1", "seeds = 100000000000", 1),
        "z_episodes_huge": text.replace("[z]\nepisodes = 2", "[z]\nepisodes = 100000000", 1),
        "empty": "",
    }
    paths = []
    for name, content in entries.items():
        path = os.path.join(out, name + ".toml")
        write(path, content if isinstance(content, bytes) else content.encode("utf-8"))
        paths.append(path)
    half = os.path.join(out, "truncated.toml")
    write(half, text.encode("utf-8")[: len(text) // 3])
    paths.append(half)
    directory = os.path.join(out, "a_directory.toml")
    os.makedirs(directory, exist_ok=True)
    paths.append(directory)
    return paths


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--z", required=True)
    parser.add_argument("--results", required=True)
    parser.add_argument("--grid", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--seed", type=int, default=19)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    valid = {"run": args.run, "z": args.z, "results": args.results}
    for kind, path in valid.items():
        out = os.path.join(args.out, kind)
        os.makedirs(out, exist_ok=True)
        others = [(k, p) for k, p in list(valid.items()) + [("grid", args.grid)] if k != kind]
        for entry in byte_entries(kind, path, others, out, rng) + h5_entries(kind, path, out):
            print(kind, entry)
    out = os.path.join(args.out, "grid")
    os.makedirs(out, exist_ok=True)
    for entry in grid_entries(args.grid, out, rng):
        print("grid", entry)
    return 0


if __name__ == "__main__":
    sys.exit(main())
