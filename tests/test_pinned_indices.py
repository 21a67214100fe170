"""Table 2's indices of the paper's runs, pinned at their values before issue 28 (commit
5ad5348: the scalar kernel on the paper's arm, the controllers' own continuous states). The one
compiled law must keep them within the integration tolerance: the benchmark's agreement of each
index with a tight run (RK5, accuracy 1e-8; docs/speed.md), here doubled. The noisy GSF run's
steady force error is the most sensitive: two tight runs differ from each other by 7.5 %.
gsf_noise is pinned after the noise block's draws became one generator per 256 samples (the
same distribution, another realization: its seed-0 indices moved like another seed's). On
another machine of this workplace, at the same commit (numpy 2.4.6, numba 0.68.1, drake 1.51.1;
the noise draws bit-identical to numpy 2.3's, the noise-free runs within 1e-3), its steady
position error came out 0.73 % off its pin and its steady force error 15.6 % (0.609 N): round-off
grows in a noisy closed loop. Those two are allowed twice that: 2 % and 30 %."""

import dataclasses

import numpy as np
import pytest

from bounded_force.app.commands.reproduce import run_variant
from bounded_force.app.experiment import run
from bounded_force.diagrams.scenario import load_scenario

PINNED = {
    "gsf": {
        "position_error_l2_ts": 0.0668378055276041,
        "position_error_l2_ss": 0.020262124258838905,
        "force_error_l2_ts": 7.860168092187977,
        "force_error_l2_ss": 0.15033875031986005,
        "commanded_torque_linf": [
            17.013422779632773,
            75.98518547504621,
            6.021083009992619
        ],
        "applied_torque_linf": [
            17.013422779632773,
            75.98518547504621,
            6.021083009992619
        ]
    },
    "gsf_noise": {
        "position_error_l2_ts": 0.06655449207977193,
        "position_error_l2_ss": 0.018546950811274367,
        "force_error_l2_ts": 8.011451621049613,
        "force_error_l2_ss": 0.7218033650024638,
        "commanded_torque_linf": [
            17.703343586493347,
            80.0808732467869,
            14.858113896544195
        ],
        "applied_torque_linf": [
            17.703343586493347,
            80.0808732467869,
            14.858113896544195
        ]
    },
    "ref17": {
        "position_error_l2_ts": 0.041202314468716784,
        "position_error_l2_ss": 0.014913552333036328,
        "force_error_l2_ts": 8.8811302433774,
        "force_error_l2_ss": 0.19761711220358436,
        "commanded_torque_linf": [
            32.257195965616496,
            528.330423308359,
            59.07312965201441
        ],
        "applied_torque_linf": [
            32.257195965616496,
            528.330423308359,
            59.07312965201441
        ]
    },
    "osc": {
        "position_error_l2_ts": 0.06725346653427988,
        "position_error_l2_ss": 0.05217864941576623,
        "force_error_l2_ts": 8.628498995899808,
        "force_error_l2_ss": 1.357353946934521,
        "commanded_torque_linf": [
            40.57124217532213,
            66.34966670141179,
            2.1087680028832727
        ],
        "applied_torque_linf": [
            40.57124217532213,
            66.34966670141179,
            2.1087680028832727
        ]
    }
}

# Relative tolerance per run and index: twice the benchmark's agreement with a tight run.
TOLERANCE = {
    "gsf": {"force_error_l2_ss": 4e-3, "commanded_torque_linf": 8e-3, "applied_torque_linf": 8e-3},
    "gsf_noise": {"position_error_l2_ss": 2e-2, "force_error_l2_ss": 0.3, "commanded_torque_linf": 0.12,
                  "applied_torque_linf": 0.12},
}
DEFAULT_TOLERANCE = 1e-3


@pytest.mark.parametrize("key", sorted(PINNED))
def test_table2_indices_keep_their_values(key, paper_gsf_run):
    base = load_scenario()
    if key == "gsf":
        indices = paper_gsf_run.indices
    elif key == "osc":
        indices = run(scenario=dataclasses.replace(base, controller="osc")).indices
    else:
        indices = run(scenario=run_variant(base, key)).indices
    for name, pinned in PINNED[key].items():
        tolerance = TOLERANCE.get(key, {}).get(name, DEFAULT_TOLERANCE)
        np.testing.assert_allclose(indices[name], pinned, rtol=tolerance, err_msg=f"{key} {name}")
