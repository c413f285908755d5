"""Radio link models (``Scenario.radio``, mrcov_env/core/radio.py): the links against the exact
reference on random floor plans, the walls a wall model counts, the merges they allow, and the
fields' validation."""

import math

import numpy as np
import pytest
from one_world import OneWorld
from test_line_of_sight import padded, random_walls

from mrcov_env.core import kernels as K
from mrcov_env.core import radio
from mrcov_env.core import reference as R
from mrcov_env.scenario import RADIOS, Scenario


@pytest.mark.parametrize("seed", range(12))
def test_links_match_the_reference(seed):
    rng = np.random.default_rng(seed)
    w, h = (int(v) for v in rng.integers(5, 60, 2))
    blocked = random_walls(rng, w, h)
    pad = int(rng.integers(0, 3))
    n = int(rng.integers(2, 9))
    positions = rng.uniform(0, 1, (n, 2)) * (w, h)
    if rng.random() < 0.5:  # some on the integer grid: segments along grid lines, vertices
        positions[: n // 2] = np.round(positions[: n // 2])
    comm_range = float(rng.uniform(5, 80))
    params = (float(rng.uniform(0, 30)), float(rng.uniform(0.4, 6)) * 1e9,
              float(rng.uniform(0, 10)), float(rng.uniform(-90, -40)))  # fmt: skip
    for name in RADIOS:
        got = radio.links(positions, radio.RADIO_MODELS[name], comm_range**2, padded(blocked, pad),
                          pad, *params)  # fmt: skip
        want = R.radio_links(positions, name, comm_range, blocked, *params)
        assert np.array_equal(got, want), name
        assert np.array_equal(got, got.T) and not got.diagonal().any()


def test_the_multiwall_model_counts_walls_not_cells():
    blocked = np.zeros((40, 10), bool)
    blocked[10:13, :] = True  # 3 cells thick: one wall
    blocked[20, :] = True
    blocked[22, :] = True  # two thin walls with a free cell between them: two
    plane = padded(blocked, 0)
    a, b, c = (5.5, 5.5), (16.5, 5.5), (30.5, 5.5)
    assert radio.walls_crossed(plane, 0, *a, *b, 99) == 1
    assert radio.walls_crossed(plane, 0, *b, *c, 99) == 2
    assert radio.walls_crossed(plane, 0, *a, *c, 99) == 3
    d = math.dist(a, c)
    fspl = 20 * math.log10(4 * math.pi * d * 2.4e9 / 299_792_458.0)
    assert radio.received_power_dbm(d, 3, 20.0, 2.4e9, 3.4) == pytest.approx(20 - fspl - 10.2)
    # free space at 2.4 GHz: 40.05 dB at 1 m (also closer), +6.02 dB per doubling
    assert radio.free_space_loss_db(1.0, 2.4e9) == pytest.approx(40.05, abs=0.01)
    assert radio.free_space_loss_db(0.1, 2.4e9) == radio.free_space_loss_db(1.0, 2.4e9)
    assert radio.free_space_loss_db(2.0, 2.4e9) - radio.free_space_loss_db(1.0, 2.4e9) == (
        pytest.approx(6.02, abs=0.01)
    )


def walled(tmp_path, **kw) -> Scenario:
    """Two robots either side of a wall three cells thick, 20 m apart."""
    blocked = np.zeros((40, 20), bool)
    blocked[19:22, :] = True
    path = tmp_path / "wall.npy"
    np.save(path, blocked)
    return Scenario(map_file=str(path), n_robots=2, start_positions=((10.5, 10.5), (30.5, 10.5)),
                    n_mines=0, vision_radius=5.0, comm_range=50.0, obs_local_size=8,
                    obs_global_size=8, **kw)  # fmt: skip


@pytest.mark.parametrize(
    "kw, up",
    [
        ({}, True),  # disk: in range
        ({"radio": "line_of_sight"}, False),
        ({"radio": "multiwall"}, True),  # 20 - 66.1 - 3.4 = -49.5 dBm >= -65
        ({"radio": "multiwall", "radio_wall_loss_db": 20.0}, False),  # -66.1 dBm < -65
        ({"radio": "multiwall", "radio_sensitivity_dbm": -40.0}, False),
        ({"radio": "multiwall", "radio_tx_power_dbm": -20.0}, False),
        ({"radio": "multiwall", "radio_frequency_ghz": 60.0}, False),  # 94 dB of free space
    ],
)
def test_merges_follow_the_radio(tmp_path, kw, up):
    world = OneWorld(walled(tmp_path, **kw), pad=4, global_size=8)
    world.reset(np.random.default_rng(0))
    k = world.knowledge
    assert k.links[0, 1] == up
    mine = [set(map(tuple, np.argwhere(k.interior(i, K.EXPLORED) != 0))) for i in range(2)]
    assert (mine[0] == mine[1]) == up  # an exchange gives each the other's cells
    world.step(np.zeros((2, 2)))
    assert k.links[0, 1] == up


def test_the_default_radio_is_the_disk():
    s = Scenario(comm_range=75.0)
    assert s.radio == "disk" and s.radio_frequency_ghz == 2.4
    assert (s.radio_tx_power_dbm, s.radio_wall_loss_db, s.radio_sensitivity_dbm) == (
        20.0, 3.4, -65.0)  # fmt: skip


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"radio": "multiwall"}, "radio"),  # without comm_range: nothing to exchange
        ({"radio_tx_power_dbm": 10.0}, "radio_tx_power_dbm"),
        ({"radio_frequency_ghz": 5.0}, "radio_frequency_ghz"),
        ({"radio_wall_loss_db": 5.0}, "radio_wall_loss_db"),
        ({"radio_sensitivity_dbm": -80.0}, "radio_sensitivity_dbm"),
        ({"comm_range": 50.0, "radio": "multi_wall"}, "radio"),
        ({"comm_range": 50.0, "radio_tx_power_dbm": 101.0}, "radio_tx_power_dbm"),
        ({"comm_range": 50.0, "radio_tx_power_dbm": math.nan}, "radio_tx_power_dbm"),
        ({"comm_range": 50.0, "radio_frequency_ghz": 0.0}, "radio_frequency_ghz"),
        ({"comm_range": 50.0, "radio_frequency_ghz": 2e3}, "radio_frequency_ghz"),
        ({"comm_range": 50.0, "radio_wall_loss_db": -1.0}, "radio_wall_loss_db"),
        ({"comm_range": 50.0, "radio_wall_loss_db": math.inf}, "radio_wall_loss_db"),
        ({"comm_range": 50.0, "radio_sensitivity_dbm": -201.0}, "radio_sensitivity_dbm"),
    ],
)
def test_bad_values_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"^Scenario.{field} = ") as exc:
        Scenario(**kwargs)
    msg = str(exc.value)
    assert "\n" not in msg and "expected" in msg
    if "comm_range" not in kwargs:
        assert "comm_range=None" in msg


def test_a_misspelt_model_names_the_nearest():
    with pytest.raises(ValueError, match="did you mean 'line_of_sight'"):
        Scenario(comm_range=50.0, radio="line-of-sight")
    with pytest.raises(TypeError, match="Scenario.radio_wall_loss_db must be a real number"):
        Scenario(comm_range=50.0, radio_wall_loss_db="3 dB")
    with pytest.raises(TypeError, match="Scenario.line_of_sight must be a bool"):
        Scenario(line_of_sight="yes")


def test_toml_round_trip(tmp_path):
    for s in (Scenario(comm_range=60.0, radio="multiwall", radio_tx_power_dbm=15.0,
                       radio_frequency_ghz=5.0, radio_wall_loss_db=6.9,
                       radio_sensitivity_dbm=-82.0, line_of_sight=True),
              Scenario(comm_range=60.0, radio="line_of_sight")):  # fmt: skip
        path = tmp_path / "s.toml"
        s.to_toml(path)
        assert Scenario.from_toml(path) == s


def test_fuzzed_radio_and_sight_fields_are_refused_or_run():
    """Valid, near-miss and absurd values of the new fields, alone and together, on a small map
    with obstacles: each is refused at construction (ValueError or TypeError), or runs cleanly."""
    from fuzzing import BAD, FUZZ
    from hypothesis import given
    from hypothesis import strategies as st
    from test_fuzz_scenarios import SMALL, rollout_or_reject

    fields = {
        "line_of_sight": st.booleans(),
        "comm_range": st.none() | st.floats(0.0, 60.0),
        "radio": st.sampled_from(RADIOS) | st.sampled_from(["wall", "LOS", ""]),
        "radio_tx_power_dbm": st.floats(-120.0, 120.0),
        "radio_frequency_ghz": st.floats(-1.0, 2000.0),
        "radio_wall_loss_db": st.floats(-5.0, 300.0),
        "radio_sensitivity_dbm": st.floats(-250.0, 150.0),
    }
    walls = ((10.0, 16.0, 4.0), (22.0, 10.0, 3.0))

    @FUZZ
    @given(st.fixed_dictionaries({}, optional={k: v | BAD for k, v in fields.items()}))
    def run(kw):
        rollout_or_reject({**SMALL, "obstacles": walls, "start_positions": "random", **kw})

    run()
