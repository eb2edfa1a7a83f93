import numpy as np

from physmodpo_core.metrics import foot_skating_ratio, jerk


def test_jerk_of_a_cubic_is_its_third_derivative():
    fps = 30.0
    t = np.arange(40) / fps
    p = np.zeros((40, 2, 3))
    p[:, 0, 0] = 2.0 * t ** 3  # third derivative 12 m/s^3
    assert abs(jerk(p, fps) - 6.0) < 1e-6  # mean over the two joints: (12 + 0) / 2
    assert jerk(p[:3], fps) == 0.0


def test_skating_counts_low_fast_frames_only():
    fps = 30.0
    n = 31
    p = np.zeros((n, 1, 3))
    p[:, 0, 0] = np.arange(n) / fps * 1.0  # 1 m/s
    p[:, 0, 2] = 0.02  # in contact
    assert foot_skating_ratio(p, fps, [0]) == 1.0
    p[:, 0, 2] = 0.2  # in the air: swinging, not skating
    assert foot_skating_ratio(p, fps, [0]) == 0.0
    p[:, 0, 2] = 0.02
    p[:, 0, 0] = np.arange(n) / fps * 0.2  # slow
    assert foot_skating_ratio(p, fps, [0]) == 0.0
