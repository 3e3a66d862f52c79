"""The identified-model memo: the same record identified once, another record or setting again."""

import numpy as np

from tuning import identify
from tuning._memo import Memo, forget_all, record_key


def test_pbsid_identifies_a_record_once_and_forgets_on_request(rng):
    u = rng.standard_normal(3000)
    y = np.convolve(u, [0.0, 0.5, 0.25])[:3000] + 0.01 * rng.standard_normal(3000)
    first = identify.pbsid(u, y, 2, past=10)
    assert identify.pbsid(u, y, 2, past=10) is first  # the bandwidth search's repeats cost nothing
    assert identify.pbsid(u, y, 2, past=12) is not first  # another setting is another model
    assert identify.pbsid(u, y + 1e-9, 2, past=10) is not first  # another record too
    forget_all()
    again = identify.pbsid(u, y, 2, past=10)
    assert again is not first and np.allclose(again.A, first.A)


def test_a_memo_keeps_the_last_size_results():
    memo, made = Memo(2), []
    for k in (1, 2, 3, 1):
        memo.get_or_make(record_key(np.array([k])), lambda k=k: made.append(k) or k)
    assert made == [1, 2, 3, 1]  # 1 was dropped when 3 came
