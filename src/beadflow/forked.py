"""One piece of work in a forked child process while this process goes on (a second core's worth).

:func:`start` runs ``fn(*args)`` in a child forked from this process (nothing is imported again, the
arguments are not pickled) and returns a function that gives its result, sent back pickled through a
pipe. Where forking is not safe (another thread is running, or the platform has no ``fork``) or the
child fails, ``fn(*args)`` runs in this process when the result is asked for, so the caller gets the
same answer either way, and any error is raised here, in the caller's process. The child writes no
file and prints nothing: whatever it computes, this process writes.
"""
from __future__ import annotations

import os
import pickle


def can_fork() -> bool:
    """Whether :func:`start` forks here: ``fork`` exists and this process runs a single thread."""
    import multiprocessing
    import threading

    return "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1


def start(fn, *args):
    """Start ``fn(*args)`` in a forked child; returns a function of no argument that gives its result."""
    if not can_fork():
        return lambda: fn(*args)
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child, args=(send, fn, args), daemon=True)
    child.start()
    send.close()

    def result():
        try:
            data = recv.recv_bytes()
        except EOFError:  # the child died without sending
            data = None
        finally:
            recv.close()
            child.join()
        if data is None or child.exitcode != 0:
            return fn(*args)
        return pickle.loads(data)

    return result


def _child(send, fn, args):
    """In the child: compute, send, and leave at once (no exit handlers, no flush of the parent's buffered
    output, no traceback: on any failure the parent computes the result itself)."""
    code = 1
    try:
        send.send_bytes(pickle.dumps(fn(*args), protocol=pickle.HIGHEST_PROTOCOL))
        code = 0
    except BaseException:  # noqa: BLE001 - the parent computes it again and reports any error there
        pass
    finally:
        send.close()
        os._exit(code)
