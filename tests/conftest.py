"""Shared fixtures.

``reformulation`` runs a test once per DCS reformulation: every simulation
and optimal control accuracy test must hold, with the same tolerances, for
Stewart's reformulation and for the Heaviside step reformulation.
"""

from __future__ import annotations

import pytest

from fesd.reformulation import REFORMULATIONS


@pytest.fixture(params=sorted(REFORMULATIONS))
def reformulation(request: pytest.FixtureRequest) -> str:
    return request.param


# The cases of about 8.5 s or more (`pytest --durations=40` of the whole suite on the
# 2-core machine, 2026-12-22, seconds): left to `python -m pytest -m slow`, which
# .ci/run runs after the README's test command, so that command stays under 8 min.
# Most of them are NOSBENCH solves (skipped where ../shared is absent) and
# Stewart-reformulation OCPs with many elements.
SLOW = {
    "test_active_set.py::test_tfpob_step_3_is_solved_by_continuing_the_homotopy_that_gave_up": 115,
    "test_active_set.py::test_a_branch_dearer_than_its_relaxed_point_does_not_end_phase_one"
    "[DSCSP_001_020_003_1_RIIA_STEP_4_IEC_0]": 84,
    "test_active_set.py::test_phase_one_looks_one_nlp_past_an_accepted_branch": 51,
    "test_exits.py::test_sliding_mode_ocp_reaches_one_optimum_with_every_scheme"
    "[stewart-gauss_legendre-3]": 39,
    "test_contact.py::test_floor_and_wall_two_contacts[stewart]": 31,
    "test_exits.py::test_stewart_anitescu_elements_do_not_collapse[stewart]": 15,
    "test_exits.py::test_stewart_anitescu_elements_do_not_collapse[heaviside]": 13,
    "test_ocp.py::test_stewart_anitescu_fesd_finds_the_optimum_from_every_guess[stewart]": 14,
    "test_ocp.py::test_stewart_anitescu_fesd_finds_the_optimum_from_every_guess[heaviside]": 12,
    "test_cli.py::test_ocp_stewart_anitescu": 11,
    "test_examples.py::test_example_runs[push_box_ocp.py]": 10,
    "test_contact.py::test_contact_ocp_physical_time_against_referee": 10,
    "test_active_set.py::test_timf1d_step_3_is_solved_by_the_grouped_fallback": 17,
    "test_readme.py::test_snippet_prints_what_the_text_says[README.md:238]": 16,
    "test_examples.py::test_example_runs[sliding_mode_mpc.py]": 12,
    "test_examples.py::test_example_runs[ball_bounce_ocp.py]": 12,
    "test_contact.py::test_landing_with_friction_closed_form_and_referee[stewart]": 11,
    "test_heaviside.py::test_irma_splits_steps_that_cannot_hold_their_switches": 10,
    "test_lecture.py::test_order_loss": 10,
    "test_ocp.py::test_given_ipopt_options_keep_the_tuned_barrier_settings": 9,
    "test_exits.py::test_sliding_mode_ocp_reaches_the_target_by_the_reference[heaviside-10]": 9,
    "test_examples.py::test_example_runs[sliding_mode_ocp.py]": 9,
    "test_contact.py::test_contact_ocp_through_impacts_against_referee": 9,
    "test_results_io.py::test_cli_ocp_save": 9,
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.nodeid.removeprefix("tests/") in SLOW:
            item.add_marker(pytest.mark.slow)
