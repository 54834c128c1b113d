"""Loaded at start-up by every Python process whose PYTHONPATH begins with this folder (a command a test runs,
and its spawned workers): keeps the process off the network, loopback only, as the tests' own guard does.
Blocked attempts are written to $VT_NETWORK_GUARD_LOG."""

import importlib.util
import os
import sys

_spec = importlib.util.spec_from_file_location(
    "_vt_hub_server", os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "hub_server.py"))
_module = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = _module  # its dataclasses look their module up
_spec.loader.exec_module(_module)
_module.guard_this_process(os.environ.get("VT_NETWORK_GUARD_LOG"))
