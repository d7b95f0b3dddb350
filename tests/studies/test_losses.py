import pytest

from studies.losses import area_loss, reward_loss


def test_area_loss_by_hand():
    # Intervals: (1+3)/2 = 2, (3+2)/2 = 2.5, (2+6)/2 = 4 -> mean 8.5 / 3.
    assert area_loss([1.0, 3.0, 2.0, 6.0]) == pytest.approx(-8.5 / 3)


def test_reward_loss_by_hand():
    returns = list(range(1000))
    assert reward_loss(returns) == pytest.approx(-sum(range(500, 1000)) / 500)
    assert reward_loss([1.0, 2.0, 3.0], last_n=2) == pytest.approx(-2.5)


def test_loss_errors():
    with pytest.raises(ValueError, match="2 episodes"):
        area_loss([1.0])
    with pytest.raises(ValueError, match="last_n"):
        reward_loss([], 5)


def test_bootstrap_is_deterministic_and_pessimistic():
    from studies.losses import bootstrap_random_state, trial_loss

    x = [-50.0, -40.0, -45.0, -60.0, -30.0, -55.0, -41.0, -48.0]
    a = trial_loss(x, bootstrap_random_state(7, 3), n_resamples=2000)
    b = trial_loss(x, bootstrap_random_state(7, 3), n_resamples=2000)
    assert a == b
    assert a.ci_low < a.mean < a.value == a.ci_high
    c = trial_loss(x, bootstrap_random_state(7, 4), n_resamples=2000)
    assert c != a  # another trial number, another random state
    # Same mean (-46.125) as x, four times the spread around it: only the width of the
    # interval can make its loss higher.
    mean = sum(x) / len(x)
    spread = [mean + 4.0 * (v - mean) for v in x]
    wide = trial_loss(spread, bootstrap_random_state(7, 3), n_resamples=2000)
    assert wide.mean == pytest.approx(a.mean)
    assert wide.value > a.value + 5.0  # more spread, higher (worse) loss


def test_bootstrap_rejects_nan_and_handles_no_spread():
    from studies.losses import bootstrap_random_state, trial_loss

    with pytest.raises(ValueError, match="finite"):
        trial_loss([1.0, float("nan")], bootstrap_random_state(0, 0))
    same = trial_loss([2.0, 2.0, 2.0], bootstrap_random_state(0, 0))
    assert same.value == same.mean == 2.0
