"""Choose the Mitsuba 3 variant at run time: cuda_ad_rgb, then llvm_ad_rgb, then scalar_rgb.

A broken LLVM (libLLVM 15/16 with Dr.Jit) aborts the whole process on the first render, which no
`try` can catch, and a missing CUDA driver can do the same. So each JIT variant is probed once by
rendering a tiny scene in a subprocess; the verdict is kept in a small JSON cache keyed by the
Mitsuba version and `DRJIT_LIBLLVM_PATH`, so later runs pay nothing. The environment variable
`SCEMOS_MITSUBA_VARIANT` overrides the choice (it must name an installed variant).
"""

from __future__ import annotations

import glob
import json
import os
import re
import subprocess
import sys

from scemos_jax.errors import ScemosError
from scemos_jax.io_utils import atomic_write_json

ENV_OVERRIDE = "SCEMOS_MITSUBA_VARIANT"
PREFERENCE = ("cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")
PROBE_TIMEOUT_S = 180.0
MIN_GOOD_LLVM = 17  # Dr.Jit aborts with LLVM 15/16; 19 is known to work here
_LLVM_DIRS = ("/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib", "/usr/local/lib")

# Renders an 8×8 image of one triangle; prints OK only if the pixels came back finite.
_PROBE_SCRIPT = """
import sys
import mitsuba as mi
mi.set_variant(sys.argv[1])
import numpy as np
scene = mi.load_dict({
    "type": "scene", "integrator": {"type": "direct"},
    "sensor": {"type": "perspective", "fov": 45,
               "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0]),
               "film": {"type": "hdrfilm", "width": 8, "height": 8},
               "sampler": {"type": "independent", "sample_count": 2}},
    "emitter": {"type": "constant"},
    "shape": {"type": "rectangle"},
})
image = np.array(mi.render(scene, spp=2))
print("OK" if np.isfinite(image).all() and image.shape == (8, 8, 3) else "BAD")
"""


def prefer_newest_llvm() -> str | None:
    """Point Dr.Jit at the newest libLLVM ≥ 17 on the system unless DRJIT_LIBLLVM_PATH is already set.

    Without this, Dr.Jit may load an older libLLVM it finds first (LLVM 15 on Debian 12) and the
    fast variant would be ruled out although a good LLVM is installed (`apt-get install libllvm19`).
    Returns the path in use, if any. Must run before Mitsuba initialises its LLVM backend.
    """
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return os.environ["DRJIT_LIBLLVM_PATH"]
    found = []
    for folder in _LLVM_DIRS:
        for path in glob.glob(os.path.join(folder, "libLLVM-*.so*")) + glob.glob(os.path.join(folder, "libLLVM.so.*")):
            match = re.search(r"libLLVM(?:-|\.so\.)(\d+)", os.path.basename(path))
            if match and int(match.group(1)) >= MIN_GOOD_LLVM:
                found.append((int(match.group(1)), path))
    if not found:
        return None
    os.environ["DRJIT_LIBLLVM_PATH"] = max(found)[1]
    return os.environ["DRJIT_LIBLLVM_PATH"]


def probe_cache_path() -> str:
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "scemos_jax", "mitsuba_probe.json")


def _cache_key(variant: str) -> str:
    import mitsuba as mi

    return f"{variant}|mitsuba={mi.__version__}|DRJIT_LIBLLVM_PATH={os.environ.get('DRJIT_LIBLLVM_PATH', '')}"


def _read_cache() -> dict:
    try:
        with open(probe_cache_path()) as f:
            data = json.load(f)
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _write_cache(data: dict) -> None:
    path = probe_cache_path()
    try:
        atomic_write_json(path, data)
    except OSError:
        pass  # a read-only home only costs a re-probe next time


def run_probe(variant: str, timeout_s: float = PROBE_TIMEOUT_S) -> tuple[bool, str]:
    """Render a tiny scene with `variant` in a subprocess; returns (works, reason)."""
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE_SCRIPT, variant], capture_output=True, text=True,
                              timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return False, f"probe timed out after {timeout_s:.0f} s"
    if proc.returncode == 0 and proc.stdout.strip().endswith("OK"):
        return True, "rendered"
    tail = (proc.stderr or proc.stdout).strip().splitlines()
    return False, f"exit code {proc.returncode}: {tail[0][:200] if tail else 'no output'}"


def variant_works(variant: str) -> bool:
    """Whether `variant` renders here: scalar_rgb always; JIT variants by the cached subprocess probe."""
    if variant.startswith("scalar"):
        return True
    if variant.startswith("cuda") and not _cuda_device_present():
        return False
    key = _cache_key(variant)
    cache = _read_cache()
    if key in cache and isinstance(cache[key], dict) and "ok" in cache[key]:
        return bool(cache[key]["ok"])
    ok, reason = run_probe(variant)
    cache = _read_cache()
    cache[key] = {"ok": ok, "reason": reason}
    _write_cache(cache)
    return ok


def _cuda_device_present() -> bool:
    # Cheap pre-check so machines without an NVIDIA driver never spawn a CUDA probe.
    return os.path.exists("/dev/nvidiactl") or os.path.exists("/dev/nvidia0")


def installed_variants() -> list[str]:
    import mitsuba as mi

    return list(mi.variants())


def select_variant(requested: str | None = None) -> str:
    """The variant to render with: `requested`, else $SCEMOS_MITSUBA_VARIANT, else the first that works
    of cuda_ad_rgb, llvm_ad_rgb, scalar_rgb. Raises ScemosError for an unknown variant name."""
    prefer_newest_llvm()
    choice = requested or os.environ.get(ENV_OVERRIDE) or None
    installed = installed_variants()
    if choice is not None:
        if choice not in installed:
            raise ScemosError(f"Mitsuba variant {choice!r} is not installed (have: {', '.join(installed)})")
        return choice
    for variant in PREFERENCE:
        if variant in installed and variant_works(variant):
            return variant
    raise ScemosError(f"no usable Mitsuba RGB variant (installed: {', '.join(installed)})")


def working_variants() -> list[str]:
    """All RGB variants of PREFERENCE that render here (probing as needed), best first."""
    prefer_newest_llvm()
    installed = installed_variants()
    return [v for v in PREFERENCE if v in installed and variant_works(v)]
