import dataclasses
import json
import os

import numpy as np

from softregen import provenance


@dataclasses.dataclass(frozen=True)
class _Cfg:
    steps: int = 3
    shape: tuple = (7, 7, 7)


def test_record_holds_config_seed_and_code_version():
    rec = provenance.record(_Cfg(), seed=5, wall_s=np.float64(1.5))
    assert rec["config"] == {"steps": 3, "shape": [7, 7, 7]}
    assert rec["seed"] == 5 and rec["wall_s"] == 1.5
    assert rec["code_version"]
    json.dumps(rec)  # plain JSON all the way down


def test_atomic_write_replaces_whole_file_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "sub" / "state.json"
    provenance.atomic_write_json(p, {"a": np.arange(3)})
    provenance.atomic_write_json(p, {"a": [9]})
    assert json.loads(p.read_text()) == {"a": [9]}
    assert os.listdir(p.parent) == ["state.json"]


def test_atomic_torch_save_round_trip(tmp_path):
    import torch

    p = provenance.atomic_torch_save({"w": torch.ones(2)}, tmp_path / "ckpt.pt")
    assert torch.equal(torch.load(p)["w"], torch.ones(2))


def test_sigterm_requests_collects_signals_and_puts_the_old_handler_back():
    import signal
    import threading

    before = signal.getsignal(signal.SIGTERM)
    with provenance.sigterm_requests() as asked:
        assert not asked
        os.kill(os.getpid(), signal.SIGTERM)  # the process lives on: the request is only recorded
        assert asked == [True]
    assert signal.getsignal(signal.SIGTERM) is before
    seen = []

    def in_a_thread():  # no handler can be installed there: nothing to collect, no error
        with provenance.sigterm_requests() as asked:
            seen.append(list(asked))

    t = threading.Thread(target=in_a_thread)
    t.start()
    t.join()
    assert seen == [[]]
