"""Preloaded by the local pool's forkserver (pendubot.sweep.executors): there it asks the kernel for SIGTERM when the
sweep process dies (Linux), so that the forkserver does not outlive it (its workers then get theirs), and removes
its socket's folder on the way out."""
from pendubot.sweep.lifeline import forkserver_follows_parent, forkserver_frame

_frame = forkserver_frame()
if _frame is not None:
    forkserver_follows_parent(_frame)
del _frame
