"""The nodes freeze their start-up heap and watch the collector's pauses (runtime/heap.py)."""

from __future__ import annotations

import gc
import os
import re
from collections.abc import Callable, Iterator

import pytest

from afc_embedded.cli import controller as controller_cli
from afc_embedded.cli import supervisor as supervisor_cli
from afc_embedded.runtime import heap
from sim_plant import cli as plant_cli


@pytest.fixture(autouse=True)
def _unfreeze() -> Iterator[None]:
    # A node process freezes its heap for good; the test process must not keep it frozen.
    yield
    gc.unfreeze()
    for cb in [c for c in gc.callbacks if isinstance(c, heap.GcPauses)]:
        gc.callbacks.remove(cb)


def test_prepare_freezes_the_start_up_heap_and_times_every_collection() -> None:
    keep = [[i] for i in range(1000)]  # containers alive at start-up
    watch = heap.prepare_for_realtime()
    assert watch.frozen == gc.get_freeze_count() >= len(keep)
    assert watch in gc.callbacks
    gc.collect(0)
    gc.collect()  # a full collection: counted as such
    assert watch.collections >= 2
    assert watch.full_collections >= 1
    assert watch.longest_s > 0.0
    line = watch.line()
    assert re.search(r"\d+ objects frozen at start, \d+ collections \(\d+ full\)", line), line
    watch.stop()
    assert watch not in gc.callbacks
    n = watch.collections
    gc.collect()
    assert watch.collections == n  # stopped: no longer counting


def test_a_full_collection_after_freezing_walks_only_what_came_later() -> None:
    # The point of freezing: a full collection no longer visits the start-up objects.
    keep = [[i] for i in range(20000)]
    heap.prepare_for_realtime()
    assert gc.get_freeze_count() >= len(keep)
    assert len(gc.get_objects(generation=2)) < len(keep) // 10


def _spy(monkeypatch: pytest.MonkeyPatch, module: object) -> list[heap.GcPauses]:
    made: list[heap.GcPauses] = []
    real: Callable[[], heap.GcPauses] = heap.prepare_for_realtime

    def spy() -> heap.GcPauses:
        w = real()
        made.append(w)
        return w

    monkeypatch.setattr(module, "prepare_for_realtime", spy)
    return made


@pytest.mark.parametrize(
    ("module", "prog"),
    [
        (controller_cli, "afc-controller"),
        (plant_cli, "afc-sim-plant"),
        (supervisor_cli, "afc-supervisor"),
    ],
)
def test_every_node_freezes_before_its_loop_and_reports_the_pauses(
    module: object, prog: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    made = _spy(monkeypatch, module)
    ch = f"heap-{prog}-{os.getpid()}"
    rc = module.main(["-i", "virtual", "-c", ch, "--duration", "0.05"])  # type: ignore[attr-defined]
    assert rc == 0
    assert len(made) == 1 and made[0].frozen > 0
    assert made[0] not in gc.callbacks  # stopped when the loop ended
    err = capsys.readouterr().err
    summary = [ln for ln in err.splitlines() if ln.startswith(f"{prog}:")][-1]
    assert made[0].line() in summary, summary
