"""A task is added by one module and one MJCF file: tests/plugins/throwaway_block.{py,xml}, declared
as a third-party distribution declares a task (an entry point in its own metadata), runs through
the whole loop with the reference planner on the `sufia trial run` path, ends in success, and
replays exactly."""

from __future__ import annotations

import json

from test_plugins import PLUGINS, sufia, write_distribution


def test_a_task_from_outside_sufia_runs_the_whole_loop_and_replays(tmp_path):
    root = write_distribution(
        tmp_path / "site", "sufia-throwaway", {"sufia.tasks": {"throwaway_block_lift": "throwaway_block:ThrowawayBlockLift"}}
    )
    path, store = [root, PLUGINS], tmp_path / "store"
    listed = sufia("plugins", "--kind", "task", "--format", "json", pythonpath=path)
    assert listed.returncode == 0, listed.stderr
    (row,) = [r for r in json.loads(listed.stdout)["plugins"] if r["name"] == "throwaway_block_lift"]
    assert row["origin"] == "distribution sufia-throwaway 0.1"

    ran = sufia("trial", "run", "--task", "throwaway_block_lift", "--seed", "3", "--format", "json", pythonpath=path, store=store)
    assert ran.returncode == 0, ran.stderr
    (trial,) = json.loads(ran.stdout)["trials"]
    assert (trial["task"], trial["outcome"], trial["success"]) == ("throwaway_block_lift", "success", True)
    assert trial["llm_calls"] == 2  # locate, then grasp and lift: the task's own reference plan

    shown = sufia("trial", "show", trial["id"], "--format", "json", pythonpath=path, store=store)
    assert shown.returncode == 0, shown.stderr
    assert "Pick up the block and lift it." in shown.stdout  # the task's own instruction was sent

    replayed = sufia("replay", trial["id"], "--format", "json", pythonpath=path, store=store)
    assert replayed.returncode == 0, replayed.stdout + replayed.stderr
    assert "identical" in replayed.stdout

    # Without the distribution on the path the task is unknown, named, and exit code 2.
    gone = sufia("trial", "run", "--task", "throwaway_block_lift", store=store)
    assert gone.returncode == 2 and "unknown task 'throwaway_block_lift'" in gone.stderr
