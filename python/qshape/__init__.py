"""qshape from Python: its environment batches, shaping potentials and results files.

    make_vec(task, num_envs, seed=0, precision="float", threads=1, tasks=None, copy=True) -> VecEnv
        a batch of environments stepped in C++, with Gymnasium's vector API
        (same-step autoreset: Gymnasium 1.x AutoresetMode.SAME_STEP); with
        copy=False, step() and reset() return read-only views of the batch
        (no copies), valid until the next step() or reset()
    Potential(run_file, z_file, target_task, kind="z", seed=0, tasks=None)
        the shaping potential of a trained source: .phi(obs[, torques])
    read_results(path) -> (runs, curves)
        a results file of `qshape experiment` as two pandas DataFrames
    build_info
        the build's version, git commit, compiler, flags and kernel target (as files record them)

The reference is docs/python.md.
"""

from ._qshape import Potential, VecEnv, __version__, build_info, make_vec, task_names
from .results import parse_method, read_results

__all__ = ["Potential", "VecEnv", "__version__", "build_info", "make_vec", "parse_method", "read_results", "task_names"]
