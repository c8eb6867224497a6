"""Which checkpoint a restart continues and which ones pruning deletes: by validity and
lineage, never by file name alone (issue 15, item 2)."""
import json
import logging
import tomllib


from dtfehydro.io.checkpoint import (HEAD, latest_checkpoint, list_checkpoints, prune_checkpoints,
                                     read_checkpoint)
from tests.restart.test_restart import assert_same_run

from .conftest import restart, run


def names(out):
    return [p.name for p in list_checkpoints(out / "checkpoints")]


def gamma_of(ckpt):
    return tomllib.loads(ckpt.config_toml)["hydro"]["gamma"]


def test_branch_from_an_old_checkpoint_keeps_its_own_checkpoints(tmp_path):
    """restart --checkpoint OLD with keep = 1: the stale newer files of the old run are the
    ones deleted, not the branch's; the next plain restart continues the branch."""
    out = tmp_path / "run"
    assert run(out, "checkpoint.every_steps=2", "run.max_steps=10") == 0
    assert names(out) == ["checkpoint_000006.h5", "checkpoint_000008.h5",
                          "checkpoint_000010.h5"]
    old6 = out / "checkpoints" / "checkpoint_000006.h5"
    assert restart(out, "run.max_steps=9", "checkpoint.every_steps=1", "checkpoint.keep=1",
                   extra=["--checkpoint", str(old6)]) == 0
    assert names(out) == ["checkpoint_000009.h5"]         # main kept the stale step 10
    head = json.loads((out / "checkpoints" / HEAD).read_text())
    c = latest_checkpoint(out / "checkpoints")
    assert c.state.step == 9 and c.lineage == head["lineage"]
    assert head["ancestors"][0]["step"] == 6
    assert restart(out, "run.max_steps=1000") == 0         # continues the branch at 9
    c = latest_checkpoint(out / "checkpoints")
    assert c.ancestors[0] == {"lineage": head["lineage"], "step": 9,
                              "overrides": ["run.max_steps=1000"]}
    assert c.state.t == 0.06 and names(out) == [f"checkpoint_{c.state.step:06d}.h5"]


def test_a_set_branch_is_what_a_later_plain_restart_continues(tmp_path):
    out = tmp_path / "run"
    assert run(out, "checkpoint.every_steps=2", "run.max_steps=10") == 0
    old4 = out / "checkpoints" / "checkpoint_000006.h5"
    assert restart(out, "hydro.gamma=1.4", "run.max_steps=7",
                   extra=["--checkpoint", str(old4)]) == 0
    c = latest_checkpoint(out / "checkpoints")
    assert (c.state.step, gamma_of(c)) == (7, 1.4)        # not the old step 10, gamma 5/3
    assert restart(out, "run.max_steps=9") == 0
    c = latest_checkpoint(out / "checkpoints")
    assert (c.state.step, gamma_of(c)) == (9, 1.4)
    assert "checkpoint_000010.h5" not in names(out)       # the abandoned branch: deleted
    # the public prune_checkpoints goes by lineage too: keep = 1 keeps the branch's newest
    prune_checkpoints(out / "checkpoints", 1)
    assert names(out) == ["checkpoint_000009.h5"]


def test_a_branch_without_a_checkpoint_yet_keeps_its_changes(tmp_path, caplog):
    """A branch that stopped before its first checkpoint: the plain restart continues the
    checkpoint it branched from, with the branch's --set changes applied again."""
    out = tmp_path / "run"
    assert run(out, "checkpoint.every_steps=2", "run.max_steps=10") == 0
    old6 = out / "checkpoints" / "checkpoint_000006.h5"
    # max_steps = 6: the branch starts and stops at once, writing no checkpoint of its own
    assert restart(out, "hydro.gamma=1.4", "run.max_steps=6",
                   extra=["--checkpoint", str(old6)]) == 0
    with caplog.at_level(logging.WARNING, logger="dtfehydro"):
        assert restart(out, "run.max_steps=8") == 0
    assert "has no valid checkpoint; continuing its parent checkpoint_000006.h5" in caplog.text
    c = latest_checkpoint(out / "checkpoints")
    assert (c.state.step, gamma_of(c)) == (8, 1.4)


def test_fallback_with_keep_1_keeps_a_valid_checkpoint(tmp_path, reference):
    """After a fallback the damaged newer file is not what survives pruning."""
    out = tmp_path / "run"
    assert run(out, "checkpoint.every_steps=3", "run.max_steps=7", "checkpoint.keep=2") == 0
    assert names(out) == ["checkpoint_000006.h5", "checkpoint_000007.h5"]
    newest = out / "checkpoints" / "checkpoint_000007.h5"
    newest.write_bytes(newest.read_bytes()[:4000])
    assert restart(out, "run.max_steps=9", "checkpoint.keep=1") == 0
    assert names(out) == ["checkpoint_000009.h5"]
    assert read_checkpoint(out / "checkpoints" / "checkpoint_000009.h5").state.step == 9
    assert restart(out, "run.max_steps=1000") == 0
    assert_same_run(reference, out)


def test_killed_fresh_run_is_not_resumed_from_an_older_run(tmp_path):
    """--overwrite removes the earlier run's checkpoints; a restart of the new run before it
    wrote one finds none (exit 2), instead of resuming the earlier run."""
    out = tmp_path / "run"
    assert run(out, "run.max_steps=5") == 0
    assert run(out, "run.max_steps=2", "checkpoint.at_end=false", extra=["--overwrite"]) == 0
    assert names(out) == []
    assert restart(out) == 2
