"""The forcing q̄1 cos(ω̄1 τ) of rod 1 (Eq. 8 in physical form) fed to MuJoCo at its own evaluation times.

MuJoCo has no time-dependent load in MJCF.  The model (:mod:`.build`) carries the
forcing as a ``motor`` on joint 1 with gear q̄1; its control u = cos(ω̄1 τ) must be
set from outside.  Three ways, the ``forcing`` option of the engine:

* ``"native"`` (default): MuJoCo's control callback ``mjcb_control`` as a C function
  (compiled once into the mbxval cache with ``$CC``/gcc against the headers shipped
  with the ``mujoco`` wheel, installed through ctypes as the bindings document:
  "the GIL will not be acquired each time the callback is entered").  MuJoCo calls it
  inside every ``mj_forward``, so RK4 sees the forcing at each stage at the stage's
  time and keeps its order 4; no Python runs per step.
* ``"python"``: the same callback as a Python function (no compiler needed; the
  bindings take the GIL at every call: measured 3.5x the cost per RK4 step).
* ``"hold"``: the control of each step is cos(ω̄1 τ_n) at the step's start, handed to
  ``mujoco.rollout`` as its control sequence (zero-order hold).  No callback, but the
  load is then piecewise constant, which limits every integrator to order 1.

The callback acts only on models that carry the custom numeric ``mbxval_forcing``
(actuator index, ω̄1 [rad/s]) and leaves any other model alone, so
installing it (process-wide, as MuJoCo's callbacks are) cannot disturb other users.
"""
from __future__ import annotations

import ctypes
import hashlib
import math
import os
import subprocess
import tempfile
import threading
from pathlib import Path

__all__ = ["FORCING_MODES", "native_callback", "python_callback", "installed", "ForcingError"]

FORCING_MODES = ("native", "python", "hold")

_SOURCE = r"""
/* mbxval: the forcing law of the triple pendulum as MuJoCo's control callback.
   ctrl[a] = cos(omega * time) for a model whose custom numeric "mbxval_forcing"
   holds (a, omega); any other model is left alone. */
#include <math.h>
#include <string.h>
#include <mujoco/mujoco.h>

void mbxval_forcing(const mjModel* m, mjData* d) {
  for (int i = 0; i < m->nnumeric; i++) {
    if (m->numeric_size[i] == 2 && strcmp(m->names + m->name_numericadr[i], "mbxval_forcing") == 0) {
      const mjtNum* p = m->numeric_data + m->numeric_adr[i];
      int a = (int)p[0];
      if (a >= 0 && a < m->nu) {
        d->ctrl[a] = cos(p[1] * d->time);
      }
      return;
    }
  }
}
"""


class ForcingError(RuntimeError):
    """The native forcing callback cannot be built (no compiler, no MuJoCo headers)."""


_lock = threading.Lock()
_native = None


def _cache_dir() -> Path:
    env = os.environ.get("MBXVAL_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "mbxval"


def _include_dir() -> Path:
    import mujoco
    inc = Path(mujoco.__file__).parent / "include"
    if not (inc / "mujoco" / "mujoco.h").is_file():
        raise ForcingError(f"the mujoco package ships no C headers under {inc}; use forcing='python'")
    return inc


def native_callback():
    """The compiled callback (a ctypes function), built on first use and cached per MuJoCo version."""
    global _native
    with _lock:
        if _native is not None:
            return _native
        import mujoco
        key = hashlib.sha256((_SOURCE + mujoco.__version__).encode()).hexdigest()[:16]
        lib = _cache_dir() / f"mujoco_forcing_{key}.so"
        if not lib.is_file():
            inc = _include_dir()
            cc = os.environ.get("CC") or "gcc"
            lib.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory() as tmp:
                src = Path(tmp) / "forcing.c"
                src.write_text(_SOURCE)
                out = Path(tmp) / lib.name
                try:
                    subprocess.run([cc, "-O2", "-shared", "-fPIC", f"-I{inc}", str(src), "-o", str(out), "-lm"],
                                   check=True, capture_output=True, text=True)
                except FileNotFoundError:
                    raise ForcingError(f"no C compiler ({cc!r}) for the native forcing callback; install gcc, "
                                       "set CC, or use forcing='python'") from None
                except subprocess.CalledProcessError as exc:
                    raise ForcingError(f"compiling the native forcing callback failed: {exc.stderr.strip()}; "
                                       "use forcing='python'") from None
                os.replace(out, lib)  # atomic: concurrent builds never see half a file
        _native = ctypes.CDLL(str(lib)).mbxval_forcing
        return _native


def python_callback(m, d):
    """The same law in Python (what ``forcing='python'`` installs)."""
    for i in range(m.nnumeric):
        if m.numeric_size[i] == 2 and m.numeric(i).name == "mbxval_forcing":
            a, omega = m.numeric_data[m.numeric_adr[i]:m.numeric_adr[i] + 2]
            if 0 <= int(a) < m.nu:
                d.ctrl[int(a)] = math.cos(omega * d.time)
            return


class installed:
    """Context manager: MuJoCo's control callback set for ``mode`` ('native', 'python'; 'hold':
    none), the previous callback restored on exit."""

    def __init__(self, mode: str):
        if mode not in FORCING_MODES:
            raise ValueError(f"forcing: expected one of {', '.join(FORCING_MODES)}, got {mode!r}")
        self.mode = mode
        self.callback = native_callback() if mode == "native" else python_callback if mode == "python" else None

    def __enter__(self):
        import mujoco
        try:
            self.previous = mujoco.get_mjcb_control()
        except Exception:  # noqa: BLE001 - a callback not installed through the bindings
            self.previous = None
        mujoco.set_mjcb_control(self.callback)
        return self

    def __exit__(self, *exc):
        import mujoco
        mujoco.set_mjcb_control(self.previous)
        return False
