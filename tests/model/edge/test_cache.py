"""EdgeCache: a bounded, thread-safe, picklable store of located edges."""
import pickle
import threading

import numpy as np

from beadflow.model.edge.cache import EdgeCache, edge_key


def test_get_put_export_merge():
    c = EdgeCache()
    k1, k2 = edge_key(1.0, 1e-4, 0.05, 0.0), edge_key(1.0, 1e-4, 0.05, 0.0, wall="coupled")
    assert k1 != k2 and k2[0] == "coupled"
    c.put({k1: (1.5, 1e-6, None)})
    assert c.get([k1, k2]) == [(1.5, 1e-6, None), None]
    other = EdgeCache({k2: (0.9, 1e-6, None)})
    c.merge(other)
    assert len(c) == 2 and c.export([k2, ("missing",)]) == {k2: (0.9, 1e-6, None)}
    c.merge({k1: (1.6, 1e-6, None)})
    assert c.get([k1])[0][0] == 1.6


def test_bounded_least_recently_stored_first():
    c = EdgeCache(size=3)
    for i in range(5):
        c.put({edge_key(float(i), 1.0, 0.1, 0.0): (float(i), 0.0, None)})
    assert sorted(k[0] for k in c.export()) == [2.0, 3.0, 4.0]


def test_pickles_with_its_entries_and_a_new_lock():
    state = (np.linspace(0, 1, 5), 0.25)
    c = EdgeCache({edge_key(2.0, 1e-4, 0.05, 0.0): (3.0, 1e-5, state)}, size=10)
    back = pickle.loads(pickle.dumps(c))
    assert back.size == 10 and len(back) == 1
    (P, est, st), = back.export().values()
    assert (P, est) == (3.0, 1e-5) and np.array_equal(st[0], state[0])
    back.put({edge_key(9.0, 1.0, 0.1, 0.0): (1.0, 0.0, None)})  # the lock works after unpickling
    assert len(back) == 2 and len(c) == 1


def test_threads_putting_and_reading_at_once():
    c = EdgeCache(size=500)
    errors = []

    def work(t):
        try:
            for i in range(400):
                c.put({edge_key(float(t), float(i), 0.1, 0.0): (float(i), 0.0, None)})
                c.get([edge_key(float(t), float(i), 0.1, 0.0)])
                c.export()
        except Exception as exc:  # a dict changed size during iteration, say
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors and len(c) == 500
