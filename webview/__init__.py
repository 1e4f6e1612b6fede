"""The live page of a run (``swarm web``): :mod:`webview.state` reads the run, :mod:`webview.server` serves it."""
