"""The population trainer: each member trains as it would alone, whoever its mates are."""

import numpy as np
import pandas as pd
import pytest
import torch

from agents.config import DQN_SEARCH_SPACE, AgentConfigError, DQNConfig, get_preset
from agents.dqn import DQNTrainer, train
from agents.population import Member, PopulationBounds, PopulationTrainer
from agents.search_space import ParamSpec
from lander.demo_file import Demonstrations

from .conftest import slow_descent_env, synthetic_demos

ENV = slow_descent_env()  # episodes of about 20 steps
EPISODES = 3
BASE = DQNConfig(
    hidden=(16, 12),
    lr=1e-3,
    target_sync_steps=10,
    eps_start=0.5,
    eps_decay_episodes=4,
    gamma=0.9,
    batch_size=8,
    replay_capacity=2000,
)
#: Four trials that differ in every hyperparameter the population carries per member
#: (the second wraps its 30-transition ring), two layer-size tuples, 1 to 3 seeds.
MEMBERS = [
    Member(BASE, (0, 1)),
    Member(
        BASE.replace(lr=3e-4, gamma=0.97, target_sync_steps=7, batch_size=12, replay_capacity=30),
        (2, 0, 7),
    ),
    Member(
        BASE.replace(hidden=(24, 9), eps_start=0.3, eps_final=0.05, eps_decay_episodes=2),
        (5,),
    ),
    Member(
        BASE.replace(hidden=(24, 9), batch_size=6, k_demo=3, rms_alpha=0.95, rms_eps=1e-6),
        (3, 4),
    ),
]
BOUNDS = PopulationBounds(hidden=(24, 12), batch_size=12, k_demo=3, replay_capacity=2000)


@pytest.fixture(scope="module")
def demos() -> Demonstrations:
    return synthetic_demos(ENV, 200)


@pytest.fixture(scope="module")
def alone(demos):
    """Every member of MEMBERS trained on its own by today's trainer."""
    return [train(m.config, ENV, list(m.seeds), EPISODES, demos) for m in MEMBERS]


def population(members, demos, **options):
    trainer = PopulationTrainer(members, ENV, EPISODES, demos, **options)
    assert trainer.run()
    return trainer


def assert_same(a, b):
    pd.testing.assert_frame_equal(a.episodes, b.episodes, check_exact=True)
    assert len(a.params) == len(b.params)
    for x, y in zip(a.params, b.params, strict=True):
        assert x.shape == y.shape and torch.equal(x, y)
    assert a.seeds == b.seeds and a.diverged == b.diverged


def test_grouped_members_train_bit_for_bit_as_alone(demos, alone):
    results = population(MEMBERS, demos, layout="grouped").results()
    for mine, reference in zip(results, alone, strict=True):
        assert_same(reference, mine)


def test_padded_members_match_alone(demos, alone):
    """A member at the bounds is bit for bit; below them its GEMMs sum over padded
    (zero) units in another order, so its numbers may differ in the last bits of each
    update, to a relative 1e-4 over these few hundred updates (float32's 1.2e-7 per
    rounding, compounded); no greedy action flips here, so the returns are exact."""
    at_bounds = MEMBERS[0].config.replace(hidden=BOUNDS.hidden, batch_size=12, k_demo=3)
    members = [*MEMBERS, Member(at_bounds, (6,))]
    results = population(members, demos, bounds=BOUNDS).results()
    assert_same(train(at_bounds, ENV, [6], EPISODES, demos), results[-1])
    for mine, reference in zip(results[:-1], alone, strict=True):
        pd.testing.assert_series_equal(reference.episodes["return"], mine.episodes["return"])
        np.testing.assert_allclose(
            reference.episodes["mean_loss"], mine.episodes["mean_loss"], rtol=1e-4
        )
        for x, y in zip(reference.params, mine.params, strict=True):
            torch.testing.assert_close(y, x, rtol=1e-4, atol=1e-6)


def test_fixed_shapes_match_the_default_path(demos, alone):
    """One update over the bounds' rows with padded rows masked (the accelerator's path):
    the masked mean sums in another order than DQNTrainer's, hence the tolerance above."""
    trainer = population(MEMBERS, demos, bounds=BOUNDS, fixed_shapes=True)
    for mine, reference in zip(trainer.results(), alone, strict=True):
        pd.testing.assert_series_equal(reference.episodes["return"], mine.episodes["return"])
        for x, y in zip(reference.params, mine.params, strict=True):
            torch.testing.assert_close(y, x, rtol=1e-4, atol=1e-6)
    waste = trainer.waste()
    assert waste.computed == waste.seed_steps  # nobody leaves a fixed-shape batch


@pytest.mark.parametrize("layout", ["padded", "grouped"])
def test_a_member_is_unchanged_when_its_mates_change(demos, layout):
    me = MEMBERS[2]
    mates = [[], [MEMBERS[0]], [MEMBERS[3], MEMBERS[1], MEMBERS[0]]]
    runs = [
        population([*others, me], demos, bounds=BOUNDS, layout=layout).results()[-1]
        for others in mates
    ]
    for other in runs[1:]:
        assert_same(runs[0], other)


def test_members_finish_at_different_times_and_the_waiting_is_counted(demos):
    trainer = population(MEMBERS, demos, layout="grouped")
    results = trainer.results()
    # Every seed's episodes follow one another from step 0: its last ends at their sum.
    seed_end = [r.episodes.groupby("seed")["steps"].sum() for r in results]
    member_end = [int(ends.max()) for ends in seed_end]
    total = max(member_end)
    assert trainer.global_step == total and len(set(member_end)) > 1
    slots = sum(len(m.seeds) for m in MEMBERS)
    waiting_members = sum(
        len(m.seeds) * (total - end) for m, end in zip(MEMBERS, member_end, strict=True)
    )
    waiting_seeds = sum(int((total - ends).sum()) for ends in seed_end)
    waste = trainer.waste()
    assert waste.seed_steps == slots * total
    assert waste.after_member_finished == trainer.member_steps_wasted == waiting_members > 0
    assert waste.after_seed_finished == waiting_seeds > waiting_members
    assert waste.computed == slots * total - waiting_seeds  # finished seeds leave the batch
    assert waste.fraction == pytest.approx(waiting_members / (slots * total))
    assert trainer.member_steps == member_end


def test_a_diverging_seed_stops_and_its_mates_carry_on(demos, alone):
    """As in DQNTrainer: the seed stops with the weights it had, the others carry on."""
    trainer = PopulationTrainer(MEMBERS, ENV, EPISODES, demos, layout="grouped")
    program = trainer.programs[0]
    k = [program.slots[j].seed for j in program.live].index(0)  # member 0's seed 0
    assert program.slots[program.live[k]].member == 0
    with torch.no_grad():
        program.params[-2][k] = float("inf")
    trainer.run()
    results = trainer.results()
    reference = DQNTrainer(MEMBERS[0].config, ENV, list(MEMBERS[0].seeds), EPISODES, demos)
    with torch.no_grad():
        reference.params[-2][0] = float("inf")
    reference.run()
    assert results[0].diverged == {0: 1}
    assert (results[0].episodes.seed == 0).sum() == 0
    assert_same(reference.result(), results[0])
    for mine, other in zip(results[1:], alone[1:], strict=True):
        assert_same(other, mine)


def test_checkpoint_resume_is_bit_for_bit(tmp_path, demos):
    straight = population(MEMBERS, demos, bounds=BOUNDS)
    interrupted = PopulationTrainer(MEMBERS, ENV, EPISODES, demos, bounds=BOUNDS)
    assert not interrupted.run(max_steps=37, checkpoint_dir=tmp_path)
    del interrupted
    resumed = PopulationTrainer.load_checkpoint(tmp_path, demos)
    assert resumed.run()
    for a, b in zip(straight.results(), resumed.results(), strict=True):
        assert_same(a, b)
    assert straight.waste() == resumed.waste()


def test_bounds_of_the_chapter_4_search_space():
    base = get_preset("reward-optimised")
    bounds = PopulationBounds.from_search_space(DQN_SEARCH_SPACE, base)
    assert bounds == PopulationBounds((300, 300, 300), 128, 0, 100_000)
    deeper = {
        "hidden_4": ParamSpec(type="int", low=10, high=40),
        "k_demo": ParamSpec(type="categorical", choices=[0, 26, 52]),
        "gamma": ParamSpec(type="float", low=0.01, high=0.1, log=True, transform="one_minus"),
    }
    bounds = PopulationBounds.from_search_space(deeper, base)
    assert bounds == PopulationBounds((150, 65, 165, 40), 104, 52, 100_000)
    bounds = PopulationBounds.from_search_space(deeper, base, batch_total=130)
    assert (bounds.batch_size, bounds.k_demo) == (130, 52)


def test_bounds_of_the_members_themselves():
    bounds = PopulationBounds.of(MEMBERS)
    assert bounds == PopulationBounds((24, 12), 12, 3, 2000)


def one(**overrides):
    return [Member(BASE.replace(**overrides), (0,))]


AT_BOUNDS = {"bounds": BOUNDS}
M0 = r"members\[0\]\.config\."


@pytest.mark.parametrize(
    ("members", "options", "field"),
    [
        ([], {}, "members = "),
        ([Member(BASE, (1, 1))], {}, r"members\[0\]\.seeds = "),
        ([*one(), *one(hidden=(8,))], {}, r"members\[1\]\.config\.hidden = "),
        (one(hidden=(30, 12)), AT_BOUNDS, M0 + "hidden = "),
        (one(hidden=(8,)), AT_BOUNDS, M0 + "hidden = "),
        (one(batch_size=13), AT_BOUNDS, M0 + "batch_size = 13"),
        (one(k_demo=5), AT_BOUNDS, M0 + "k_demo = 5"),
        (one(replay_capacity=4000), AT_BOUNDS, M0 + "replay_capacity = 4000"),
        (one(), {"layout": "stacked"}, "layout = 'stacked'"),
        (one(), {"device": "tpu"}, "device = 'tpu'"),
    ],
)
def test_bad_input_is_one_line_naming_the_field(members, options, field, demos):
    with pytest.raises(AgentConfigError, match=field) as caught:
        PopulationTrainer(members, ENV, EPISODES, demos, **options)
    assert "\n" not in str(caught.value)


def test_k_demo_without_demonstrations_names_the_member():
    with pytest.raises(AgentConfigError, match=r"members\[1\]\.config\.k_demo = 3"):
        PopulationTrainer([MEMBERS[0], MEMBERS[3]], ENV, EPISODES, layout="grouped")


def test_depths_may_differ_when_grouped(demos):
    members = [Member(BASE, (0,)), Member(BASE.replace(hidden=(8,)), (0,))]
    trainer = PopulationTrainer(members, ENV, 1, demos, layout="grouped")
    assert [p.hidden for p in trainer.programs] == [(16, 12), (8,)]


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_an_unavailable_device_says_what_is_available():
    with pytest.raises(AgentConfigError, match=r"device = 'cuda': not available .*allowed: cpu"):
        PopulationTrainer([Member(BASE, (0,))], ENV, 1, device="cuda")
