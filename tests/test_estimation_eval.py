"""The filter evaluation's aims hold on a short seeded run (benchmarks/filter_eval.py --quick).

The benchmark prints the full table on 200 s flights; here the same code runs on 60 s flights
and every aim of issue 5 (lag <= 1 tick, noise below raw QTM, gap (a) >= 1 s and (b) >= 308 ms
before 20 mm, outlier p99 within 1.2x, offsets converging under IMU bias and QTM tilt) must be
met. Seeded, so deterministic; no timing involved.
"""

from __future__ import annotations

import importlib.util

from conftest import REPO


def test_filter_eval_quick_meets_every_aim(capsys):
    spec = importlib.util.spec_from_file_location("filter_eval",
                                                  REPO / "benchmarks" / "filter_eval.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    rc = module.main(["--quick", "--seed", "2"])
    table = capsys.readouterr().out
    assert rc == 0, table
    assert " NO" not in table
    assert "(b) both gone" in table and "outliers" in table and "bias+tilt" in table
