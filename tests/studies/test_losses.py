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
