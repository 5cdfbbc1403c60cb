"""The local process pool (ebtas_mav.executors.process_pool) and what a leg solve loads.

Both run in a fresh interpreter: this test process has long loaded the solver and cvxpy, and forked workers
would inherit them."""
from __future__ import annotations

import json
import subprocess
import sys

POOL = r"""
import json, os, sys
from ebtas_mav.executors import process_pool

def state():
    return {"pid": os.getpid(), "blas": os.environ.get("OPENBLAS_NUM_THREADS"),
            "sca": "ebtas_mav.trajectory.sca" in sys.modules}

if __name__ == "__main__":
    pool = process_pool(2)
    states = [f.result(timeout=60) for f in [pool.submit(state) for _ in range(4)]]
    pool.shutdown()
    print(json.dumps({"parent_sca": "ebtas_mav.trajectory.sca" in sys.modules, "workers": states}))
"""

LEG = r"""
import json, sys
from ebtas_mav.params import SystemParams
from ebtas_mav.trajectory import optimise_segment
seg = optimise_segment((0.0, 0.0), (300.0, 0.0), 80e6, [[150.0, 120.0]], SystemParams())
print(json.dumps({"cvxpy": "cvxpy" in sys.modules, "processed": seg.processed_bits}))
"""


def _run(code: str, tmp_path) -> dict:
    script = tmp_path / "probe.py"
    script.write_text(code)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_pool_sets_every_worker_up_with_one_blas_thread_and_the_leg_solver_loaded(tmp_path):
    result = _run(POOL, tmp_path)
    assert not result["parent_sca"]                    # the workers loaded it themselves, in their initializer
    for worker in result["workers"]:
        assert worker["sca"] and worker["blas"] == "1"


def test_a_leg_solved_by_the_default_backend_does_not_load_cvxpy(tmp_path):
    result = _run(LEG, tmp_path)
    assert result["processed"] >= 80e6 * (1 - 1e-6)
    assert not result["cvxpy"]
