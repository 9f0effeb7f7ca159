"""The readers of benchmarks/codegen_probe.py on IR and assembly of known content (no Taichi run here)."""

from benchmarks.codegen_probe import read_asm, read_ir

SCALAR_IR = """
define void @probe_loop_c76_0_kernel_0_serial(%struct.RuntimeContext* %context) #0 {
  %18 = tail call reassoc ninf nsz float @llvm.sqrt.f32(float %17)
  %19 = fmul reassoc ninf nsz float %18, %16
  %20 = fmul reassoc ninf nsz float %17, 1.700000e+00
  %21 = fadd reassoc ninf nsz float %19, %20
}
attributes #0 = { "target-cpu"="x86-64" "target-features"="+cx8,+sse,+sse2" }
"""

VECTOR_IR = """
  %w = fmul fast <8 x float> %a, %b
  %x = fmul contract <4 x float> %c, %d
  %y = fmul float %e, %f
"""

SCALAR_ASM = """
\tsqrtss\t%xmm1, %xmm2
\tmulss\t16384(%rax,%rsi,4), %xmm2
\tmulss\t%xmm0, %xmm1
\taddss\t%xmm2, %xmm1
"""

PACKED_ASM = """
\tvmulps\t%ymm1, %ymm2, %ymm3
\tvfmadd231ps\t%zmm0, %zmm1, %zmm2
\tvmulss\t%xmm0, %xmm1, %xmm1
"""


def test_scalar_ir_without_contraction():
    r = read_ir(SCALAR_IR)
    assert r["widest_float_vector"] == 1
    assert r["fmul_flags"] == ["reassoc ninf nsz"] and not r["contract"]
    assert r["target_cpu"] == ["x86-64"]


def test_vector_ir_with_contraction():
    r = read_ir(VECTOR_IR)
    assert r["widest_float_vector"] == 8
    assert r["fmul_flags"] == ["(none)", "contract", "fast"] and r["contract"]
    assert r["target_cpu"] == []


def test_assembly_counts():
    assert read_asm(SCALAR_ASM) == {"scalar_mul": 2, "packed_mul": 0, "fma": 0, "ymm_or_zmm": 0}
    assert read_asm(PACKED_ASM) == {"scalar_mul": 1, "packed_mul": 1, "fma": 1, "ymm_or_zmm": 6}
