"""One piece of work in a forked child process while this process goes on (a second core's worth).

:func:`start` runs ``fn(*args)`` in a child forked from this process (nothing is imported again, the
arguments are not pickled) and returns a function that gives its result, sent back pickled through a
pipe. Where forking is not safe (another thread is running, or the platform has no ``fork``) or the
child fails, ``fn(*args)`` runs in this process when the result is asked for, so the caller gets the
same answer either way, and any error is raised here, in the caller's process. The child prints
nothing and writes no file, but into a staging folder its caller made for it and then moves into place or
removes (a pipeline stage run beside another: :func:`beadflow.pipeline.engine.execute`); whatever else it
computes, this process writes.
"""
from __future__ import annotations

import contextlib
import os
import pickle


def can_fork() -> bool:
    """Whether :func:`start` forks here: ``fork`` exists and this process runs a single thread."""
    import multiprocessing
    import threading

    return "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1


def start(fn, *args):
    """Start ``fn(*args)`` in a forked child; returns a function of no argument that gives its result.

    The function's ``cancel()`` stops a child whose result will not be asked for (a caller leaving on an
    error): it would otherwise compute on, holding the caller's open files (a run lock among them) until it
    is done. A child whose caller died stops when it has computed (its result cannot be sent).
    """
    if not can_fork():
        def inline():
            return fn(*args)

        inline.cancel = lambda: None
        return inline
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child, args=(send, fn, args, recv), daemon=True)
    child.start()
    send.close()

    def cancel():
        if child.is_alive():
            child.terminate()
        child.join()
        recv.close()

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

    result.cancel = cancel
    return result


@contextlib.contextmanager
def running(fn, *args):
    """:func:`start` as a context: yields the result function, and on leaving the block stops the child
    if its result was not asked for (an error on the way out: no child computes on, holding this process's
    open files, a run lock among them; after the result, stopping is a no-op)."""
    result = start(fn, *args)
    try:
        yield result
    finally:
        result.cancel()


def _child(send, fn, args, recv):
    """In the child: compute, send, and leave at once (no exit handlers, no flush of the parent's buffered
    output, no traceback: on any failure the parent computes the result itself). The child closes its copy
    of the pipe's reading end first: were the parent gone, sending would then fail at once instead of
    waiting for ever on a pipe only the child itself could read. The inherited objects are frozen
    (``gc.freeze``): the child's collections do not walk the parent's heap (some 0.3 s in a report's
    child), nor write to its pages (which the fork shares until written)."""
    import gc

    recv.close()
    gc.freeze()  # the parent's heap is not the child's to collect: its collections see only what it makes
    code = 1
    try:
        send.send_bytes(pickle.dumps(fn(*args), protocol=pickle.HIGHEST_PROTOCOL))
        code = 0
    except BaseException:  # noqa: BLE001 - the parent computes it again and reports any error there
        pass
    finally:
        send.close()
        os._exit(code)
