"""`python -m vapo.bench` runs and reports every figure (speeds are read, never asserted)."""

import math

from vapo import bench


def test_the_bench_reports_rust_python_and_vector_figures():
    result = bench.main(["--steps", "40", "--envs", "1,2", "--json"])
    for key in ("rust_steps_per_s", "python_env_steps_per_s", "vector_1_steps_per_s",
                "vector_2_steps_per_s"):
        assert math.isfinite(result[key]) and result[key] > 0, key
    assert result["vector_2_threads"] == min(2, result["cpus"])
