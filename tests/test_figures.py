"""What the figures show, checked on the drawn axes."""

import numpy as np


def test_fig10s_tangential_panel_keeps_a_fixed_scale_and_says_it_is_zero(paper_gsf_run):
    from bounded_force.app.reports.figures import TANGENTIAL_SCALE_N, _contact_figure

    r = paper_gsf_run
    plane = r.scenario.plane.build()
    fig = _contact_figure({"gsf": {"t": r.t, "f_e": r.f_e}}, r.scenario.f_d, np.asarray(plane.normal))
    tangential = fig.axes[1]
    low, high = tangential.get_ylim()
    # f_d = (0, 5, -8.66) is 1.3e-4 N off the exact 30 deg normal: drawn at the 1 N scale,
    # not blown up to fill the panel
    f_d = np.asarray(r.scenario.f_d)
    assert np.linalg.norm(f_d - (f_d @ plane.normal) * plane.normal) < 1e-3
    assert high >= TANGENTIAL_SCALE_N and low <= 0
    assert any("zero: the contact is frictionless" in t.get_text() for t in tangential.texts)
