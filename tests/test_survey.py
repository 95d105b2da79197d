"""The survey line (paper Fig. 11): raw data hide the pipe, calibrated data show it."""

import pytest

from magbench.bench import runner
from magbench.bench.testing import SCENARIOS, with_changes
from magbench.errors import ScenarioError
from magbench.io import scenario


@pytest.fixture(scope="module")
def survey_trials():
    scn = scenario.load(SCENARIOS / "survey-pipe.yaml")
    return runner.run(scn, seeds=3).trials


def test_raw_hides_the_pipe_and_calibration_shows_it(survey_trials):
    t = survey_trials
    one = t.drop_duplicates("seed")
    # Measured over 10 seeds: raw peak-to-background 1.5-4.3 robust sigma; calibrated >= 275.
    assert (one.survey_pbr_raw < 10).all()
    assert (t.survey_pbr > 50).all()
    # The calibrated peak is within 0.15 m of the pipe (2 cm sampling; first-order differences
    # and the sway move it by up to 0.1 m even for error-free sensors: theory 0.08 m).
    assert (t.survey_peak_err_m <= 0.15).all() and (one.survey_peak_err_m_theory <= 0.1).all()


def test_survey_tensor_error_is_reported_against_the_truth(survey_trials):
    t = survey_trials
    assert t.survey_tensor_rmse.notna().all()
    assert (t.survey_tensor_rmse > 10).all()  # the calibration-site bias stays (measured ~100 nT/m)


def test_survey_line_must_have_length(tmp_path):
    import yaml

    raw = with_changes(SCENARIOS / "survey-pipe.yaml")
    raw["survey"]["end"] = raw["survey"]["start"]
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ScenarioError, match="survey.end: must differ from survey.start"):
        scenario.load(p)
