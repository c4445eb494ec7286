"""Controller magnitude families of Figures 2 (LQG/LTR) and 6 (FW-LQG)."""

import numpy as np
import pytest

from auv_cosim.design_curves import fw_lqg_curves, lqg_ltr_curves, magnitude_response, plot_curves
from auv_cosim.lqg import lqg_ltr_design

OMEGA = np.array([1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0])


def test_magnitude_response_matches_python_control():
    ctrl = lqg_ltr_design().controller()
    expected = np.abs(np.asarray(ctrl(1j * OMEGA)).ravel())
    np.testing.assert_allclose(magnitude_response(ctrl, OMEGA), expected, rtol=1e-10)


def test_lqg_families_move_the_expected_way():
    # R_c: dearer control, smaller controller gain at every frequency shown.
    rc = lqg_ltr_curves("R_c", (1.0, 10.0, 30.0, 100.0, 1000.0), omega=OMEGA)
    assert np.all(np.diff(rc.magnitude, axis=0) < 0.0)
    # R_o: noisier measurement, slower filter: the high-frequency gain drops by about the ratio of R_o.
    ro = lqg_ltr_curves("R_o", (0.01, 0.1, 1.0, 10.0), omega=OMEGA)
    assert np.all(np.diff(ro.magnitude[:, -1]) < 0.0)
    assert 5.0 < ro.magnitude[0, -1] / ro.magnitude[-1, -1] < 50.0
    # G_d: a more energetic floor disturbance, more low-frequency gain.
    gd = lqg_ltr_curves("G_d", (0.5, 5.0, 20.0), omega=OMEGA)
    assert np.all(np.diff(gd.magnitude[:, 0]) > 0.0)
    # The low-frequency end is the DC gain |K (A + B K - M C)^-1 M| of Eqs. (19)-(20).
    d = lqg_ltr_design()
    A, B, C, K, M = d.model.A, d.model.B, d.model.C, d.K, d.M
    dc = abs(float((K @ np.linalg.solve(A + B @ K - M @ C, M))[0, 0]))
    assert rc.magnitude[2, 0] == pytest.approx(dc, rel=1e-3)


def test_fw_family_ratio_one_is_lqg_and_high_frequency_drops_with_the_ratio():
    ratios = (1.0, 3.0, 10.0, 30.0, 100.0)
    fw = fw_lqg_curves("ratio", ratios, corner_rad_s=0.01, omega=OMEGA)
    lqg = lqg_ltr_curves("R_c", (30.0,), omega=OMEGA)
    np.testing.assert_allclose(fw.magnitude[0], lqg.magnitude[0], rtol=1e-9)
    hf = fw.magnitude[:, -1] / lqg.magnitude[0, -1]
    assert np.all(np.diff(hf) < 0.0)
    # F3 = F2^-1 F1 is 1/r^2 above both corners (F1 and F2^-1 each give 1/r); C_bar stays within x5 of C_LQG.
    r = np.array(ratios[1:])
    assert np.all(hf[1:] > 0.2 / r**2) and np.all(hf[1:] < 5.0 / r**2)


def test_fw_family_corner_and_refusals():
    corner = fw_lqg_curves("corner_rad_s", (0.01, 0.0628), ratio=10.0, omega=OMEGA)
    assert corner.magnitude.shape == (2, len(OMEGA)) and np.all(np.isfinite(corner.magnitude))
    with pytest.raises(ValueError, match="'k'"):
        lqg_ltr_curves("k", (1.0,))
    with pytest.raises(ValueError, match="R_c=0"):
        lqg_ltr_curves("R_c", (0.0,))


def test_plot_writes_a_png_atomically(tmp_path):
    curves = lqg_ltr_curves("R_c", (10.0, 30.0), omega=np.logspace(-3, 2, 50))
    out = tmp_path / "fig02.png"
    plot_curves(curves, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["fig02.png"]
