import numpy as np
import pytest

from mtd_core import metrics


def test_run_fractions_skip_steps_without_targets():
    counts = np.array([[1, 1, 0], [0, 0, 0], [0, 2, 2]])
    s = metrics.summarize_run(counts)
    assert s.fractions == pytest.approx([0.25, 0.5, 0.25])
    assert s.empty_steps == 1
    assert s.A == pytest.approx((1 + 0 + 4) / 3)
    assert s.A_norm == pytest.approx(0.75)


def test_aggregate_mean_and_student_t_interval():
    a = metrics.summarize_run(np.array([[1, 1]]))
    b = metrics.summarize_run(np.array([[0, 1]]))
    agg = metrics.aggregate([a, b])
    assert agg.k == pytest.approx([0.25, 0.75])
    # Two runs: sd = 0.3536, sem = 0.25, t(1) = 12.706
    assert agg.ci95 == pytest.approx([12.706 * 0.25, 12.706 * 0.25], rel=1e-4)
    assert agg.runs == 2


def test_t_quantile_table_and_expansion():
    assert metrics.t975(4) == pytest.approx(2.776)
    assert metrics.t975(49) == pytest.approx(2.0096, abs=1e-3)
    assert metrics.t975(10000) == pytest.approx(1.96, abs=1e-3)


def test_aggregate_refuses_when_no_run_saw_a_target():
    with pytest.raises(ValueError):
        metrics.aggregate([metrics.summarize_run(np.zeros((5, 3), dtype=int))])


def test_detection_counts_from_id_lists():
    counts = metrics.detection_counts([5, 6, 7, 8], [[5, 6], [6, 9], [6]], 3)
    assert counts.tolist() == [2, 1, 0, 1]      # 7, 8 unseen; 5 once; 6 three times; 9 is not a target
