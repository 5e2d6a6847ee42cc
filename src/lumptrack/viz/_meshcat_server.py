"""The meshcat server process started by :class:`lumptrack.viz.meshcat.MeshcatServer`.

``python -m lumptrack.viz._meshcat_server [--host H] [--pdeathsig] [--watchdog-fd FD]``
runs meshcat's zmq/web bridge with both its zmq socket and its web server bound to
``H`` (default ``127.0.0.1``: meshcat's own web server listens on every interface), and
ties its life to the starting process (see :mod:`lumptrack._lifetime`):

- ``--pdeathsig``: the kernel sends SIGTERM when the parent dies;
- ``--watchdog-fd FD``: the process exits when the pipe ``FD`` (whose write end only the
  parent holds) reaches end-of-file.

:class:`~lumptrack.viz.meshcat.MeshcatServer` starts it through :data:`BOOTSTRAP`, which
sets both ties before anything is imported: importing lumptrack takes seconds, and a
parent killed meanwhile must not leave a server behind. It then loads this file by its
path, not through the package, so the server never imports lumptrack (Pinocchio, numba)
at all: only meshcat's bridge, which is what it runs. That takes seconds off every
snapshot and video.
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import sys

BOOTSTRAP = """\
import ctypes, os, signal, sys, threading
argv = sys.argv[1:]
parent = int(argv[argv.index("--parent") + 1]) if "--parent" in argv else None
if "--pdeathsig" in argv and sys.platform.startswith("linux"):
    argv.remove("--pdeathsig")
    ctypes.CDLL(None).prctl(1, signal.SIGTERM, 0, 0, 0)
if "--watchdog-fd" in argv:
    at = argv.index("--watchdog-fd")
    fd = int(argv[at + 1])
    del argv[at : at + 2]
    def watch():
        try:
            while os.read(fd, 1):
                pass
        except OSError:
            pass
        os._exit(0)
    threading.Thread(target=watch, daemon=True).start()
if parent is not None and os.getppid() != parent:
    os._exit(0)
import importlib.util
at = argv.index("--server-file")
spec = importlib.util.spec_from_file_location("lumptrack_meshcat_server", argv[at + 1])
del argv[at : at + 2]
server = importlib.util.module_from_spec(spec)
spec.loader.exec_module(server)
sys.exit(server.main(argv))
"""
"""``python -c BOOTSTRAP --server-file PATH ARGS``: the server with its ties to the parent
set first, this file (``PATH``, :data:`SERVER_FILE`) loaded without the package (see the
module's description)."""

SERVER_FILE = os.path.abspath(__file__)
"""This file's path, given to :data:`BOOTSTRAP` as ``--server-file``."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lumptrack.viz._meshcat_server")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--pdeathsig", action="store_true")
    parser.add_argument("--parent", type=int, default=None)
    parser.add_argument("--watchdog-fd", type=int, default=None)
    args = parser.parse_args(argv)

    if args.pdeathsig or args.watchdog_fd is not None:  # run as a module: tie it here
        from lumptrack._lifetime import die_with_parent, watch_parent_pipe

        if args.pdeathsig:
            die_with_parent(signal.SIGTERM, parent=args.parent)
        if args.watchdog_fd is not None:
            watch_parent_pipe(args.watchdog_fd)
    signal.signal(signal.SIGTERM, lambda *_: os._exit(0))
    signal.signal(signal.SIGHUP, lambda *_: os._exit(0))

    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class Bridge(ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            app.listen = functools.partial(type(app).listen, app, address=args.host)
            return app

    bridge = Bridge(host=args.host)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
