"""What Taichi's CPU code generator makes of a loop that any vectoriser packs: vector widths, fused multiply-adds.

    python benchmarks/codegen_probe.py --json benchmarks/results/codegen_probe.json

Compiles one serial loop, ``b[i] = sqrt(a[i]) * b[i] + 1.7 * a[i]`` over f32 fields (no dependence between
iterations, unit stride), with Taichi's ``print_kernel_llvm_ir_optimized`` and ``print_kernel_asm`` on, in a
scratch folder, and reads what they wrote:

* the optimised LLVM IR of the kernel: the widest ``<N x float>`` vector type, the fast-math flags on its
  ``fmul`` (``contract`` is what lets the back end fuse a multiply and an add), the ``target-cpu`` attribute;
* the assembly of the same module (made by the target machine that Taichi's optimisation passes plan for):
  scalar (``mulss``) or packed (``mulps``) arithmetic, and any ``vfmadd``.

Also written: the CPU (``/proc/cpuinfo``: vendor, family, model, whether it has AVX2, FMA and AVX-512F) and the
host CPU name of the system's LLVM, when ``llc`` is installed (its ``--version``), for comparison: Taichi sets
its optimisation passes' target CPU to LLVM's host CPU name, with no feature string, so a CPU that its LLVM does
not know is planned for as baseline x86-64.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

PROBE = '''
import taichi as ti
ti.init(arch=ti.cpu, print_kernel_llvm_ir_optimized=True, print_kernel_asm=True, offline_cache=False,
        log_level=ti.WARN, cpu_max_num_threads=1)
a = ti.field(ti.f32, shape=4096)
b = ti.field(ti.f32, shape=4096)


@ti.kernel
def probe_loop(n: ti.i32):
    for _ in range(1):  # the inner loop is serial: LLVM's loop vectoriser sees a plain counted loop
        for i in range(n):
            b[i] = ti.sqrt(a[i]) * b[i] + 1.7 * a[i]


probe_loop(4096)
'''


def read_ir(text: str) -> dict:
    """The widest float vector, the fast-math flags of each ``fmul``, and the target CPU, from optimised IR."""
    widths = [int(w) for w in re.findall(r"<(\d+) x float>", text)]
    flags = sorted({m.strip() or "(none)" for m in re.findall(r"= fmul((?: [a-z]+)*) (?:<\d+ x )?float", text)})
    cpus = sorted(set(re.findall(r'"target-cpu"="([^"]*)"', text)))
    return {"widest_float_vector": max(widths, default=1), "fmul_flags": flags, "target_cpu": cpus,
            "contract": any("contract" in f or "fast" in f.split() for f in flags)}


def read_asm(text: str) -> dict:
    """Counts of scalar and packed single-precision multiplies and of fused multiply-adds in assembly."""
    ops = re.findall(r"^\s+(v?[a-z0-9]+)\s", text, flags=re.M)
    return {"scalar_mul": sum(op in ("mulss", "vmulss") for op in ops),
            "packed_mul": sum(op in ("mulps", "vmulps") for op in ops),
            "fma": sum(op.startswith("vfmadd") or op.startswith("vfmsub") for op in ops),
            "ymm_or_zmm": len(re.findall(r"%[yz]mm\d+", text))}


def cpu_facts() -> dict:
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {}
    first = info.split("\n\n")[0]

    def field(name):
        m = re.search(rf"^{name}\s*:\s*(.*)$", first, flags=re.M)
        return m.group(1).strip() if m else None

    flags = set((field("flags") or "").split())
    return {"vendor": field("vendor_id"), "family": field("cpu family"), "model": field("model"),
            "model_name": field("model name"), "avx2": "avx2" in flags, "fma": "fma" in flags,
            "avx512f": "avx512f" in flags}


def system_llvm_host_cpu() -> str | None:
    llc = shutil.which("llc")
    if not llc:
        return None
    out = subprocess.run([llc, "--version"], capture_output=True, text=True).stdout
    m = re.search(r"Host CPU:\s*(.*)", out)
    return m.group(1).strip() if m else None


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None, help="write the result here")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "probe.py").write_text(PROBE)  # Taichi reads a kernel's source from its file
        done = subprocess.run([sys.executable, "probe.py"], cwd=tmp, capture_output=True, text=True)
        if done.returncode:
            raise SystemExit(f"the probe kernel failed:\n{done.stderr[-2000:]}")
        ir_files = sorted(Path(tmp).glob("taichi_kernel_cpu_llvm_ir_optimized_[0-9]*.ll"))
        asm_files = sorted(Path(tmp).glob("taichi_kernel_cpu_llvm_ir_optimized_asm_*.s"))
        ir = next((f.read_text() for f in ir_files if "probe_loop" in f.read_text()), "")
        asm = "\n".join(f.read_text() for f in asm_files)
    if not ir:
        raise SystemExit("Taichi wrote no optimised IR of the probe kernel (another Taichi version?)")
    import taichi as ti

    res = {"taichi": ".".join(map(str, ti.__version__)), "cpu": cpu_facts(),
           "system_llvm_host_cpu": system_llvm_host_cpu(), "ir": read_ir(ir), "asm": read_asm(asm)}
    print(json.dumps(res, indent=2))
    if a.json:
        a.json.write_text(json.dumps(res, indent=2) + "\n")
    return res


if __name__ == "__main__":
    main()
