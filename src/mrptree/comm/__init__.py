"""What robots say to each other, independent of the middleware: the message format
(:mod:`mrptree.comm.messages`: encoding, HMAC, the guard that drops and counts bad frames) and
the transports that need no middleware (:mod:`mrptree.comm.transport`: the in-memory bus with
loss, delay and reordering, and the fault-injecting wrapper). The Zenoh transport and the
one-process-per-robot machinery are in :mod:`mrptree.net`."""
