"""Scenarios and batched envs from untrusted input (issue 22): a scenario that validates never runs
out of memory later (``memory_estimate`` against ``MAX_WORLD_BYTES`` / ``MAX_BATCH_BYTES``, and
the estimate against the peak that tracemalloc measures), TOML files are read bounded and never
hang (``/dev/zero`` is tried in a subprocess with a capped address space: the old code read it
until memory ran out), and every refusal of the scenario and the batched env is one line naming
what it refuses."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
import time
import tracemalloc

import numpy as np
import pytest

import mrcov_env
from mrcov_env import scenario as scenario_module
from mrcov_env.batched import BatchedEnv, batched_env
from mrcov_env.core import kernels, paths
from mrcov_env.core import world as world_module
from mrcov_env.observations import CHANNELS, STATE_FIELDS
from mrcov_env.presets import SCENARIOS
from mrcov_env.scenario import (
    MAX_BATCH_BYTES,
    MAX_TOML_BYTES,
    MAX_WORLD_BYTES,
    Scenario,
    check_memory,
    memory_estimate,
)

HUGE_COMM = dict(n_robots=1024, width=4096, height=4096, comm_range=75.0)  # 82.5 GiB at reset


def one_line(exc: pytest.ExceptionInfo, limit: int = 600) -> str:
    text = str(exc.value)
    assert "\n" not in text and 0 < len(text) <= limit, text[:1000]
    return text


# ---------------------------------------------------------------------- memory: the limits


def test_the_estimate_mirrors_core_layout_constants():
    assert scenario_module._PLANES == kernels.N_SHARED_PLANES
    assert scenario_module._CHANNELS == len(CHANNELS)
    assert scenario_module._STATE == len(STATE_FIELDS)
    assert scenario_module._PAIR_CHUNK == world_module._PAIR_CHUNK
    assert scenario_module._PATH_BYTES == paths.PATH_BYTES


def test_the_estimate_counts_the_frontier_path_floods():
    """Their temporaries, about 109 bytes a padded cell, dominate a big map's step."""
    big = Scenario(width=3000, height=3000, n_mines=0)
    grown = memory_estimate(big.replace(obs_frontier_path=True)) - memory_estimate(big)
    assert grown > 100 * 3000 * 3000 // 2
    walls = big.replace(obstacles=((10.0, 10.0, 5.0),))  # the env keeps their work arrays too
    kept = memory_estimate(walls.replace(obs_frontier_path=True)) - memory_estimate(walls)
    assert kept > grown + 100 * 3000 * 3000


def test_presets_and_large_valid_scenarios_fit():
    for name, s in SCENARIOS.items():
        assert 2**20 < memory_estimate(s) < 64 * 2**20, name  # at least its padded planes
        check_memory(s, 256)  # BENCHMARKS' batch sizes
    check_memory(SCENARIOS["thesis-multi5"], 1024)  # bench_batched's largest K
    assert memory_estimate(Scenario(width=4096, height=4096)) < 2**30  # the largest plain map


def test_a_world_that_cannot_be_held_is_refused_at_validation():
    t0 = time.perf_counter()
    with pytest.raises(ValueError) as exc:
        Scenario(**HUGE_COMM)
    assert time.perf_counter() - t0 < 1.0
    text = one_line(exc)
    assert text.startswith("Scenario needs about ") and "MAX_WORLD_BYTES = 8.0 GiB" in text
    for field in ("n_robots 1024", "width 4096", "height 4096", "comm_range = 75"):
        assert field in text, text
    estimate = float(text.split("about ")[1].split(" GiB")[0])
    assert estimate * 2**30 > 82.5 * 2**30  # at least the planes that failed at reset
    # replace() validates too, and the same world without per-robot maps is fine
    ok = Scenario(width=4096, height=4096, n_robots=1024)
    with pytest.raises(ValueError, match="comm_range"):
        ok.replace(comm_range=75.0)


def test_check_memory_bounds_n_envs_and_says_what_fits():
    s = SCENARIOS["thesis-multi5"]
    with pytest.raises(ValueError) as exc:
        check_memory(s, 10**4)
    text = one_line(exc)
    assert text.startswith("n_envs = 10000 is invalid") and "MAX_BATCH_BYTES = 16.0 GiB" in text
    fits = int(text.rsplit("n_envs <= ", 1)[1])
    check_memory(s, fits)
    assert memory_estimate(s, fits) <= MAX_BATCH_BYTES < memory_estimate(s, fits + 1)
    assert 5 * memory_estimate(s) < memory_estimate(s, 10) < 10 * memory_estimate(s)  # shared
    for bad, error in ((True, TypeError), (2.0, TypeError), ("3", TypeError), (0, ValueError)):
        with pytest.raises(error, match="n_envs") as exc:
            check_memory(s, bad)
        one_line(exc)
    big = Scenario(width=4096, height=4096, comm_range=50.0, n_robots=20)  # 7.5 GiB: one fits
    check_memory(big, 2)
    with pytest.raises(ValueError, match=r"^n_envs = 3 is invalid .* expected n_envs <= 2$"):
        check_memory(big, 3)
    assert MAX_WORLD_BYTES < MAX_BATCH_BYTES


def test_batched_env_refuses_n_envs_before_allocating():
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(ValueError) as exc:
            batched_env("thesis-multi5", n_envs=10**4)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t0 < 2.0 and peak < 8 * 2**20
    text = one_line(exc)
    assert "n_envs = 10000" in text and "GiB" in text and "MAX_BATCH_BYTES" in text


def test_refusals_are_value_errors_not_memory_errors_under_a_2_gib_address_space():
    """The address space capped at 2 GiB above what the imports took: the old code raised
    MemoryError (the 82.5 GiB planes at reset; world after world of a 10^4 batch)."""
    if not sys.platform.startswith("linux"):
        pytest.skip("RLIMIT_AS and /proc/self/status are Linux's")
    script = textwrap.dedent(
        """
        import resource, time
        import mrcov_env
        from mrcov_env.batched import batched_env
        from mrcov_env.scenario import Scenario

        vm = next(int(l.split()[1]) * 1024 for l in open("/proc/self/status")
                  if l.startswith("VmSize:"))
        limit = vm + 2 * 2**30
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

        def attempt(name, build):
            t0 = time.perf_counter()
            try:
                build()
                out = "built"
            except Exception as exc:  # MemoryError included
                out = type(exc).__name__ + ": " + str(exc).replace("\\n", "\\\\n")
            print(name, f"{time.perf_counter() - t0:.2f}", out, flush=True)

        attempt("world", lambda: mrcov_env.parallel_env(Scenario(
            n_robots=1024, width=4096, height=4096, comm_range=75.0)).reset(seed=0))
        attempt("batch", lambda: batched_env(n_envs=10**4))
        attempt("device", lambda: Scenario.from_toml("/dev/zero"))  # read whole before
        """
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    run = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, env=env
    )
    assert run.returncode == 0, run.stderr[-2000:]
    lines = dict(line.split(" ", 1) for line in run.stdout.splitlines())
    for name, field in (("world", "n_robots 1024"), ("batch", "n_envs = 10000")):
        seconds, out = lines[name].split(" ", 1)
        assert out.startswith("ValueError: ") and field in out and "\\n" not in out, out
        assert float(seconds) < 1.0, lines[name]
    seconds, out = lines["device"].split(" ", 1)
    assert out == (
        "UntrustedInputError: scenario file '/dev/zero' is a character device, expected a "
        "regular file"
    )


# ---------------------------------------------------------------------- memory: the estimate

MEASURED = [
    ("plain", dict(width=701, height=499, n_mines=100), 1),
    ("many mines", dict(width=503, height=401, n_mines=40000, mine_layout="clustered"), 1),
    ("sector", dict(width=601, height=449, n_mines=2000, sensor="sector", vision_radius=30.0), 1),
    ("comm", dict(width=401, height=301, n_robots=6, n_mines=100, comm_range=50.0), 1),
    (
        "flat",
        dict(
            width=311,
            height=289,
            n_robots=40,
            n_mines=90,
            obs_mode="flat",
            start_positions="spread",
        ),
        1,
    ),  # fmt: skip
    ("thin", dict(width=4001, height=21, n_robots=1, n_mines=10), 1),
    ("batch", dict(width=303, height=297, n_mines=150, obs_mode="image"), 6),
    ("batch comm", dict(width=201, height=199, n_robots=4, n_mines=40, comm_range=40.0), 3),
]


def _build_reset_step(kw: dict, n_envs: int, steps: int = 2):
    s = Scenario(**kw)
    if n_envs == 1:
        env = mrcov_env.parallel_env(s)
        env.reset(seed=0)
        for _ in range(steps):
            if env.agents:  # a small world may be covered at once
                env.step({a: env.action_space(a).sample() for a in env.agents})
        return env
    env = BatchedEnv(s, n_envs, parallel=False)  # the serial kernels: no thread-pool compile
    env.reset(seed=0)
    for _ in range(steps):
        env.step(np.stack([env.single_action_space.sample() for _ in range(env.num_slots)]))
    return env


@pytest.mark.parametrize("name, kw, n_envs", MEASURED, ids=[m[0] for m in MEASURED])
def test_the_estimate_is_within_a_sensible_factor_of_the_measured_peak(name, kw, n_envs):
    """tracemalloc's peak (numpy reports its arrays to it) around building, resetting and
    stepping, after a small world of the same kind compiled every kernel; the sizes are unusual
    so that no cached grid of an earlier test is reused."""
    small = dict(kw, width=max(40, kw["width"] // 8), height=max(40, kw["height"] // 8))
    small["n_mines"] = min(kw["n_mines"], 20)
    _build_reset_step(small, n_envs)
    tracemalloc.start()
    try:
        env = _build_reset_step(kw, n_envs)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    estimate = memory_estimate(Scenario(**kw), n_envs)
    assert 0.95 * peak <= estimate <= 2.0 * peak, (name, estimate / 2**20, peak / 2**20)
    if n_envs > 1:
        assert estimate > env.nbytes


# ---------------------------------------------------------------------- TOML files


def test_a_fifo_is_refused_without_hanging(tmp_path):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    result: list = []

    def load():
        try:
            result.append(Scenario.from_toml(fifo))
        except Exception as exc:
            result.append(exc)

    reader = threading.Thread(target=load, daemon=True)
    reader.start()
    reader.join(5.0)
    hung = reader.is_alive()
    if hung:  # the old code blocked in open(): give it a writer, and so an end of file
        os.close(os.open(fifo, os.O_WRONLY))
        reader.join(5.0)
    assert not hung, "from_toml blocked on a FIFO"
    assert isinstance(result[0], ValueError) and "FIFO" in str(result[0])
    assert "s.toml" in str(result[0]) and "\n" not in str(result[0])


def test_a_file_over_the_cap_is_refused_from_its_size(tmp_path):
    path = tmp_path / "big.toml"
    path.write_bytes(b"n_robots = 2\n" + b"#" * MAX_TOML_BYTES + b"\n")
    with pytest.raises(ValueError) as exc:
        Scenario.from_toml(path)
    text = one_line(exc)
    assert "big.toml" in text and f"at most {MAX_TOML_BYTES:,}" in text
    path.write_bytes(b"n_robots = 2\n" + b"#" * (MAX_TOML_BYTES - 100) + b"\n")
    assert Scenario.from_toml(path).n_robots == 2  # just under the cap: read


@pytest.mark.parametrize(
    "content, match",
    [
        (b"width = " + b"[" * 5000 + b"]" * 5000, "nest too deeply"),  # RecursionError before
        (b"gain_mu = " + b"{a = " * 3000 + b"1" + b"}" * 3000, "nest too deeply"),
        (b"width = " + b"9" * 5000, "is not valid TOML: .*digits"),  # a bare ValueError before
    ],
    ids=["arrays", "inline tables", "long integer"],
)
def test_unparsable_toml_is_refused_in_one_line_naming_the_file(tmp_path, content, match):
    path = tmp_path / "deep.toml"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=match) as exc:
        Scenario.from_toml(path)
    assert one_line(exc).startswith("scenario file '") and "deep.toml" in str(exc.value)


@pytest.mark.parametrize(
    "content",
    [
        b"start_headings = " + b"[" * 300 + b"1.0, " * 20_000 + b"]" * 300,  # parsable depth
        b'n_robots = "' + b"x" * 500_000 + b'"',
        b"width = 10\nheight = 10\nobstacles = [" + b"[5.0, 5.0, 50.0], " * 30_000 + b"]",
        b'start_positions = "' + b"q" * 200_000 + b'"',
        b"".join(b"unknown_key_%d = 1\n" % i for i in range(20_000)),
        b"n_robots_" + b"z" * 300_000 + b" = 1\n",
    ],
    ids=["deep list", "long string", "many obstacles", "long layout", "many keys", "long key"],
)
def test_huge_or_deep_values_give_bounded_messages(tmp_path, content):
    path = tmp_path / "huge.toml"
    path.write_bytes(content)
    with pytest.raises((ValueError, TypeError)) as exc:
        Scenario.from_toml(path)
    one_line(exc, limit=1500)  # the unknown-key hint lists the valid fields


# ---------------------------------------------------------------------- map_file


@pytest.mark.parametrize("via", ["keyword", "toml"])
def test_a_nul_byte_in_map_file_is_refused_naming_the_field(tmp_path, via):
    if via == "keyword":
        with pytest.raises(ValueError) as exc:
            Scenario(map_file="maps/a\x00b.png")
    else:
        path = tmp_path / "nul.toml"
        path.write_text('map_file = "a\\u0000b.png"\n', encoding="utf-8")
        with pytest.raises(ValueError) as exc:
            Scenario.from_toml(path)
    text = one_line(exc)
    assert text.startswith("Scenario.map_file ") and "NUL byte" in text


def test_an_unknown_home_in_map_file_is_refused_naming_the_field():
    with pytest.raises(ValueError, match=r"^Scenario.map_file = '~nosuchuser_mrcov") as exc:
        Scenario(map_file="~nosuchuser_mrcov_22/map.png")  # pathlib: RuntimeError before
    one_line(exc)


def test_a_fifo_map_file_reaches_the_loader_without_being_opened(tmp_path, monkeypatch):
    """scenario.py only resolves the path (a stat); the map loader refuses what it is."""
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    fifo = tmp_path / "map.png"
    os.mkfifo(fifo)
    seen: list[str] = []

    def loader(path, max_side):
        seen.append(str(path))
        raise ValueError(f"map file {str(path)!r} is a FIFO (named pipe), expected a regular file")

    monkeypatch.setattr(scenario_module, "load_map", loader)
    done: list = []
    thread = threading.Thread(target=lambda: done.append(_refusal(fifo)), daemon=True)
    thread.start()
    thread.join(5.0)
    if thread.is_alive():
        os.close(os.open(fifo, os.O_WRONLY))
        thread.join(5.0)
        pytest.fail("Scenario opened the FIFO map_file")
    assert seen == [str(fifo.resolve())] and "FIFO" in done[0]


def _refusal(map_file) -> str:
    try:
        Scenario(map_file=map_file)
    except ValueError as exc:
        return str(exc)
    return "accepted"


# ---------------------------------------------------------------------- the batched env


def test_repr_and_str_work_in_every_state():
    half = BatchedEnv.__new__(BatchedEnv)  # as a failed __init__ leaves it
    assert repr(half) == str(half) == "BatchedEnv(not built)"
    env = BatchedEnv("thesis-multi5", n_envs=2)
    assert repr(env) == "BatchedEnv('thesis-multi5', 300 x 300 m, 2 worlds x 5 robots)"
    env.reset(seed=0)
    assert str(env) == repr(env)
    custom = BatchedEnv(Scenario(width=40, height=30, n_robots=2, n_mines=3), n_envs=3)
    assert repr(custom) == "BatchedEnv(40 x 30 m, 3 worlds x 2 robots)"


def test_a_failed_init_still_has_a_repr():
    class Probe(BatchedEnv):
        def __init__(self, *args, **kwargs):
            try:
                super().__init__(*args, **kwargs)
            finally:
                self.shown = repr(self)  # what a traceback's locals would show

    with pytest.raises(ValueError, match="n_envs"):
        Probe("thesis-multi5", n_envs=10**4)
    probe = Probe.__new__(Probe)
    with pytest.raises(TypeError, match="parallel"):
        probe.__init__("thesis-multi5", n_envs=2, parallel="yes")
    assert probe.shown == "BatchedEnv('thesis-multi5', not built)"


@pytest.mark.parametrize("k", [-1, 2, 10**20, np.int64(-3)])
def test_world_indices_out_of_range_raise_the_same_index_error(k):
    env = BatchedEnv("thesis-multi5", n_envs=2)
    env.reset(seed=0)
    before = env.np_random(1)
    for method in (env.world, env.np_random):
        with pytest.raises(IndexError) as exc:
            method(k)
        assert one_line(exc) == f"world index {k} is out of range: expected 0 .. 1"
    assert env.np_random(1) is before


@pytest.mark.parametrize("k", ["0", 1.5, True, np.bool_(False), None, [0], np.float64(1.0)])
def test_world_indices_of_another_type_raise_a_type_error_naming_k(k):
    env = BatchedEnv("thesis-multi5", n_envs=2)
    for method in ("world", "np_random"):
        with pytest.raises(TypeError) as exc:
            getattr(env, method)(k)
        text = one_line(exc)
        assert text.startswith(f"BatchedEnv.{method}(k): k must be an integer") and (
            type(k).__name__ in text
        )
    assert env.world(np.int32(1)).step_count == 0 and env.np_random(np.uint8(0)) is None


@pytest.mark.parametrize("parallel", ["yes", 1, 0, None, 1.0, "False"])
def test_parallel_must_be_a_bool(parallel):
    with pytest.raises(TypeError) as exc:
        BatchedEnv("thesis-multi5", n_envs=2, parallel=parallel)
    text = one_line(exc)
    assert text.startswith("parallel must be a bool") and repr(parallel)[:5] in text


def test_parallel_bools_are_accepted():
    assert BatchedEnv("thesis-multi5", n_envs=2, parallel=np.bool_(False))._batch.parallel is False
    assert BatchedEnv("thesis-multi5", n_envs=2, parallel=True)._batch.parallel is True


def test_batched_messages_are_bounded():
    env = BatchedEnv("thesis-multi5", n_envs=2)
    env.reset(seed=0)
    with pytest.raises(ValueError) as exc:
        env.reset(worlds=list(range(10**5)))
    one_line(exc)
    with pytest.raises(TypeError) as exc:
        env.reset(seed=["x" * 10**5] * 3)  # three seeds for two worlds
    one_line(exc)
    with pytest.raises(TypeError) as exc:
        env.reset(worlds=["x" * 10**5])
    one_line(exc)
    with pytest.raises(ValueError) as exc:
        BatchedEnv("thesis-multi5", n_envs=10**400)
    one_line(exc)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: mrcov_env.parallel_env("thesis-multi5").reset(seed=-(10**5000)),
         "seed = <an integer of 16610 bits> is invalid"),
        (lambda: mrcov_env.parallel_env("thesis-multi5").reset(seed="x" * 10**6), "seed must be"),
        (lambda: mrcov_env.get_scenario("y" * 10**6), "unknown scenario 'yyy"),
        (lambda: mrcov_env.get_scenario(["z"] * 10**6), "got list"),
    ],
    ids=["huge-negative-seed", "string-seed", "long-preset-name", "list-preset"],
)  # fmt: skip
def test_seed_and_preset_messages_are_bounded(call, match):
    with pytest.raises((ValueError, TypeError), match=match) as info:
        call()
    assert len(str(info.value)) < 400 and "\n" not in str(info.value)
