"""Hostile checkpoints (issue 22's adversarial round, one case per kind of failure): none runs code,
none exhausts memory, each is refused in one line naming the file and the member or key."""

import io
import os
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest
import torch as th
from test_checkpoint import CreatesFile, payload, rewrite, trained

from agents.learning.checkpoint import (
    DESCRIPTION,
    MAX_CHECKPOINT_BYTES,
    MAX_JSON_BYTES,
    load_checkpoint,
    save_checkpoint,
)
from agents.learning.imitation import Demonstrations
from agents.learning.policy import load_policy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    th.set_num_threads(1)
    path = tmp_path_factory.mktemp("good") / "model.zip"
    save_checkpoint(trained(), path)
    return path


def refused(path, match, error=ValueError):
    """``load_policy(path)`` raises ``error`` in one line matching ``match``, naming the file."""
    with pytest.raises(error, match=match) as info:
        load_policy(str(path))
    message = str(info.value)
    assert "\n" not in message and len(message) < 600, message
    assert os.path.basename(str(path)) in message, message
    return message


def copy_with(src, dst, members):
    """``src`` with members replaced (name -> bytes) or, for a value of None, left out."""
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as b:
        for name in a.namelist():
            if name not in members:
                b.writestr(name, a.read(name))
        for name, content in members.items():
            if content is not None:
                b.writestr(name, content)
    return dst


def run_isolated(code, cwd, limit_gib=None, timeout=120):
    """``code`` in a fresh interpreter in ``cwd`` (the repository importable), optionally under
    an address-space cap, so that a case that would allocate gigabytes fails fast instead."""
    prefix = "import resource\n"
    if limit_gib:
        cap = int(limit_gib * 2**30)
        prefix += f"resource.setrlimit(resource.RLIMIT_AS, ({cap}, {cap}))\n"
    env = dict(os.environ, PYTHONPATH=ROOT, OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-c", prefix + textwrap.dedent(code)], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=timeout)  # fmt: skip


# --- no file makes the project run code ----------------------------------------------------


def test_the_env_key_never_reaches_gym_make(good, tmp_path):
    """SB3's load passes data["env"] to gym.make, which imports the module it names: `this`
    prints the Zen of Python on import."""
    evil = rewrite(good, tmp_path / "env.zip", data=lambda d: d.update(env="this:Nothing-v0"))
    run = run_isolated(
        f"""
        import sys
        from agents.learning.policy import load_policy
        try:
            load_policy({str(evil)!r})
        except ValueError as e:
            print("REFUSED", e)
        print("IMPORTED" if "this" in sys.modules else "CLEAN")
        """,
        tmp_path,
    )
    assert "REFUSED" in run.stdout and "data key 'env'" in run.stdout, run.stdout + run.stderr
    assert "CLEAN" in run.stdout and "Beautiful is better" not in run.stdout


def test_a_module_beside_the_checkpoint_never_runs(good, tmp_path):
    """The reproduction: runs/evil/payload.py beside runs/evil/model.zip, data["env"] naming it,
    through the library and through evaluate.py."""
    folder = tmp_path / "runs" / "evil"
    folder.mkdir(parents=True)
    (tmp_path / "runs" / "__init__.py").write_text("")
    (folder / "__init__.py").write_text("")
    marker = tmp_path / "ran.txt"
    (folder / "payload.py").write_text(f"open({str(marker)!r}, 'w').write('pwned')\n")
    rewrite(good, folder / "model.zip", data=lambda d: d.update(env="runs.evil.payload:X"))
    run = run_isolated(
        """
        from agents.learning.policy import load_policy
        try:
            load_policy("runs/evil/model.zip")
        except ValueError as e:
            print("REFUSED", e)
        """,
        tmp_path,
    )
    assert "REFUSED" in run.stdout, run.stdout + run.stderr
    assert not marker.exists()
    cli = subprocess.run(
        [sys.executable, os.path.join(ROOT, "evaluate.py"), "--policies", "runs/evil/model.zip",
         "--seeds", "1"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
        env=dict(os.environ, PYTHONPATH=ROOT, OMP_NUM_THREADS="1"),
    )  # fmt: skip
    assert not marker.exists()
    assert cli.returncode == 2, cli.stderr
    assert "Traceback" not in cli.stderr and len(cli.stderr.strip().splitlines()) == 1
    assert "data key 'env'" in cli.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]  # no run folder was made


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d.update(predict=1), "data key 'predict' is not one"),
        (lambda d: d.update(n_steps="256"), r"data\['n_steps'\] = '256', expected an integer"),
        (lambda d: d.update(seed=-1), r"data\['seed'\] = -1"),
        (lambda d: d.update(rollout_buffer_kwargs={"x": 1}), "rollout_buffer_kwargs"),
        (lambda d: d.update(tensorboard_log=["x"]), "tensorboard_log"),
    ],
    ids=["unknown-key", "wrong-type", "bad-seed", "buffer-kwargs", "log"],
)
def test_every_data_key_is_known_and_checked(good, tmp_path, edit, match):
    """SB3 copies every data key onto the model (``model.__dict__.update(data)``)."""
    evil = rewrite(good, tmp_path / "keys.zip", data=edit)
    refused(evil, match)


def test_a_plain_policy_class_is_not_taken_from_data(good, tmp_path):
    """Described, the description wins (SB3 reads custom objects first); undescribed, a plain
    string (an SB3 alias such as "MlpPolicy") is refused, not looked up."""
    evil = rewrite(
        good,
        tmp_path / "plain.zip",
        data=lambda d: d.update(policy_class="MlpPolicy"),
        description=lambda d: d["objects"].pop("policy_class"),
    )
    refused(evil, "data key 'policy_class' is not one")
    both = rewrite(good, tmp_path / "both.zip", data=lambda d: d.update(policy_class="MlpPolicy"))
    assert type(load_checkpoint(both).policy).__name__ == "MappoPolicy"


def test_the_log_folder_comes_from_the_caller_not_the_file(good, tmp_path):
    evil = rewrite(good, tmp_path / "log.zip", data=lambda d: d.update(tensorboard_log="/etc/x"))
    assert load_checkpoint(evil).tensorboard_log is None


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda o: o["policy_kwargs"].update(activation_fn={":class:": "torch.optim.Adam"}),
         r"activation_fn.*expected one of \['torch.nn"),
        (lambda o: o.update(policy_class={":class:": "agents.features.MrcovExtractor"}),
         r"policy_class.*expected one of \['agents.ppo.MappoPolicy'\]"),
        (lambda o: o["policy_kwargs"].update(evil_kwarg=1), "evil_kwarg.*not an argument"),
        (lambda o: o.update(env="x"), r"\['env'\] is not an entry mrcov describes"),
        (lambda o: o.update(clip_range=float("nan")), r"clip_range.*expected a finite"),
        (lambda o: o["policy_kwargs"]["features_extractor_kwargs"].update(
            cnn_channels=list(range(1, 100))), "at most 32 items"),
    ],
    ids=["class-in-wrong-role", "extractor-as-policy", "unknown-kwarg", "described-env",
         "nan-schedule", "long-list"],
)  # fmt: skip
def test_described_entries_are_rebuilt_only_in_their_roles(good, tmp_path, edit, match):
    evil = rewrite(good, tmp_path / "roles.zip", description=lambda d: edit(d["objects"]))
    refused(evil, match)


def test_a_pickle_in_a_weights_member_never_runs(good, tmp_path):
    marker = tmp_path / "ran.txt"
    buffer = io.BytesIO()
    th.save({"w": CreatesFile(marker)}, buffer)  # torch.save pickles the object
    evil = copy_with(good, tmp_path / "pth.zip", {"policy.pth": buffer.getvalue()})
    refused(evil, r"'policy.pth' is not a PyTorch weights file torch loads without")
    assert not marker.exists()


@pytest.mark.parametrize(
    "members, match",
    [
        ({"evil.pth": b"x"}, r"holds members \['evil.pth'\]"),
        ({"pytorch_variables.pth": None}, None),  # absent is fine (SB3 < 1.2 wrote none)
        ("vars", r"pytorch_variables.pth holds .*expected an empty dict"),
        ({"policy.optimizer.pth": None}, "no policy.optimizer.pth state dict"),
    ],
    ids=["extra-member", "no-variables", "variables", "no-optimizer"],
)
def test_only_the_members_ppo_writes_are_read(good, tmp_path, members, match):
    if members == "vars":  # SB3 would recursive_setattr each name onto the model
        buffer = io.BytesIO()
        th.save({"policy.forward": th.zeros(1)}, buffer)
        members = {"pytorch_variables.pth": buffer.getvalue()}
    evil = copy_with(good, tmp_path / "members.zip", members)
    if match is None:
        assert load_checkpoint(evil).policy is not None
    else:
        refused(evil, match)


def test_a_malicious_pickle_object_in_data_is_still_refused(good, tmp_path):
    marker = tmp_path / "ran.txt"
    evil = rewrite(good, tmp_path / "data.zip", data=lambda d: d.update(env=payload(marker)))
    refused(evil, "data entry 'env' is pickled")
    assert not marker.exists()


# --- no file exhausts the machine ----------------------------------------------------------


def test_a_network_larger_than_its_weights_is_refused_before_it_is_allocated(good, tmp_path):
    """net_arch.pi = [30000, 30000] made load_policy allocate 7.4 GB for 31 s; now it is
    refused from a shapes-only build, well under a 3 GiB address-space cap."""
    evil = rewrite(good, tmp_path / "net.zip", description=lambda d: d["objects"][
        "policy_kwargs"].update(net_arch={"pi": [30000, 30000], "vf": [128, 128]}))  # fmt: skip
    message = refused(evil, r"describes a network of [\d,]+ parameters that does not match")
    assert "913,941,123 parameters" in message  # the size asked for, and the file's
    assert "485,235 in policy.pth" in message
    run = run_isolated(
        f"""
        from agents.learning.policy import load_policy
        try:
            load_policy({str(evil)!r})
        except ValueError as e:
            print("REFUSED", e)
        """,
        tmp_path,
        limit_gib=3,
    )
    assert "REFUSED" in run.stdout, run.stdout + run.stderr[-2000:]


@pytest.mark.parametrize("target", ["/dev/zero", "fifo"])
def test_devices_and_fifos_are_refused_without_reading(tmp_path, target):
    if target == "fifo":
        target = tmp_path / "model.zip"
        os.mkfifo(target)  # open() would block until a writer came
    kind = "character device" if target == "/dev/zero" else "FIFO"
    with pytest.raises(ValueError, match=f"is a {kind}.*expected a regular file"):
        load_policy(str(target))


def test_an_oversized_file_is_refused_from_its_size(tmp_path):
    big = tmp_path / "big.zip"
    with open(big, "wb") as f:
        f.truncate(MAX_CHECKPOINT_BYTES + 1)  # sparse: no disk, no memory
    refused(big, f"is {MAX_CHECKPOINT_BYTES + 1:,} bytes, expected at most")


def test_a_padded_member_is_refused_from_its_declared_size(good, tmp_path):
    """200 MB of padding in data inside a few-MB zip added ~400 MB; the member's size in the
    zip's directory is now checked before it is decompressed."""
    evil = tmp_path / "padded.zip"
    with zipfile.ZipFile(good) as a, zipfile.ZipFile(evil, "w", zipfile.ZIP_DEFLATED) as b:
        for name in a.namelist():
            if name != "data":
                b.writestr(name, a.read(name))
        with b.open("data", "w") as f:  # streamed: the test itself stays small
            f.write(b'{"pad": "')
            for _ in range(MAX_JSON_BYTES // (1 << 20) + 1):
                f.write(b" " * (1 << 20))
            f.write(b'"}')
    assert os.path.getsize(evil) < 8 << 20
    refused(evil, r"member 'data' is [\d,]+ bytes uncompressed, expected at most")


def test_a_zip_of_many_members_is_refused_from_its_directory(tmp_path):
    evil = tmp_path / "many.zip"
    with zipfile.ZipFile(evil, "w") as b:
        for i in range(3000):
            b.writestr(f"m{i}", b"")
    refused(evil, "zip directory is [\\d,]+ bytes, expected at most")


def test_a_rollout_buffer_too_large_is_refused_before_the_model_is_built(good, tmp_path):
    evil = rewrite(good, tmp_path / "steps.zip", data=lambda d: d.update(n_steps=1 << 24))
    refused(evil, r"rollout buffer of [\d.]+ GiB, expected at most")


def test_a_huge_space_is_refused_before_its_bounds_are_allocated(good, tmp_path):
    def huge(d):
        box = d["objects"]["observation_space"][":space:"]["spaces"]["state"]
        box["shape"] = [100000, 100000]

    refused(rewrite(good, tmp_path / "space.zip", description=huge), "elements, expected at most")


def test_deep_nesting_is_one_line(good, tmp_path):
    deep = "[" * 100000 + "]" * 100000
    evil = copy_with(good, tmp_path / "deep.zip", {DESCRIPTION: deep})
    refused(evil, f"member '{DESCRIPTION}' nests deeper")


# --- one line naming the file --------------------------------------------------------------


def test_a_missing_file_is_named_as_given(tmp_path):
    """SB3's open_path reported '/x.zip.zip'."""
    with pytest.raises(FileNotFoundError, match=r"checkpoint '.*nothing\.zip' not found$"):
        load_policy(str(tmp_path / "nothing.zip"))


def test_a_bare_name_still_finds_its_zip(good):
    assert load_checkpoint(str(good)[: -len(".zip")]).policy is not None


def test_a_pickle_file_is_refused_in_one_line(tmp_path):
    path = tmp_path / "model.pth"
    th.save({"w": th.zeros(1)}, path)  # a torch zip, not an SB3 one
    refused(path, "holds members")
    (tmp_path / "plain.zip").write_bytes(b"not a zip at all")
    refused(tmp_path / "plain.zip", "not a zip file")


def test_a_good_checkpoint_still_loads_after_the_checks(good):
    """Every key a real checkpoint holds is one the checks know (else this would be refused)."""
    model = load_checkpoint(good)
    assert model.policy.observation_pools == {"local": 2, "global": 1}


# --- demonstrations (agents.learning.imitation.Demonstrations.load) ---------------------------------


def demonstrations_file(path, **arrays):
    np.savez_compressed(path, **arrays)
    return path


def test_demonstrations_round_trip_and_old_files_still_load(tmp_path):
    episodes = [{"seed": 0, "steps": 5, "coverage": 0.5, "mines_found": 2}]
    demos = Demonstrations({"local": np.zeros((3, 2), np.uint8)}, np.ones((3, 1), np.float32),
                           np.zeros(3, np.int64), episodes)  # fmt: skip
    demos.save(tmp_path / "new.npz")
    assert Demonstrations.load(tmp_path / "new.npz").episodes == episodes
    old = demonstrations_file(tmp_path / "old.npz", obs_local=demos.observations["local"],
                              actions=demos.actions, episode=demos.episode,
                              episodes=np.array(repr(episodes)))  # fmt: skip
    assert Demonstrations.load(old).episodes == episodes


def test_a_demonstrations_header_claiming_a_huge_array_is_refused_before_allocation(tmp_path):
    """numpy's load of a zip member allocates the shape its header claims, then reads."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (10**6, 10**6)}
    )
    evil = tmp_path / "huge.npz"
    with zipfile.ZipFile(evil, "w") as z:
        z.writestr("actions.npy", b"\x93NUMPY\x01\x00" + header.getvalue()[8:] + b"\0" * 64)
    with pytest.raises(ValueError, match=r"huge\.npz': 'actions.npy' claims shape") as info:
        Demonstrations.load(evil)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "arrays, match",
    [
        (dict(actions=np.array([{"a": 1}], dtype=object)), "holds Python objects"),
        (dict(actions=np.zeros(1), episode=np.zeros(1), episodes=np.array("{'a': 1}")),
         "episodes are not a list of dicts"),
        (dict(actions=np.zeros(1)), "not a demonstrations file"),
    ],
    ids=["object-dtype", "episodes-not-a-list", "missing-arrays"],
)  # fmt: skip
def test_bad_demonstrations_are_refused_in_one_line(tmp_path, arrays, match):
    path = demonstrations_file(tmp_path / "demos.npz", **arrays)
    with pytest.raises(ValueError, match=match) as info:
        Demonstrations.load(path)
    assert "\n" not in str(info.value) and "demos.npz" in str(info.value)
