"""Taichi's front end with its debug positions memoised (taichi_dem.runtime): the strings Taichi makes."""

import pytest
import taichi as ti

from taichi_dem import runtime


def _make_class():
    @ti.data_oriented
    class Kernels:
        def __init__(self):
            self.x = ti.field(ti.f32, shape=8)

        @ti.kernel
        def busy(self, a: ti.f32) -> ti.f32:
            s = 0.0
            for i in self.x:
                if self.x[i] > a and i % 2 == 0:
                    self.x[i] = ti.sqrt(self.x[i]) * a + ti.max(a, 1.0)
                s += self.x[i] * (1.0 + a)
            return s

        @ti.kernel
        def faulty(self):
            for i in self.x:
                self.x[i] = 2.0 * undefined_name  # noqa: F821

    return Kernels


def test_memoised_positions_equal_taichis_for_every_node():
    """Two instances of one class (each instantiates its kernels anew, the second from the memo): every
    position string equals the one Taichi's own function makes for that node."""
    runtime.ensure()
    from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext

    memo = ASTTransformerContext.get_pos_info
    assert getattr(memo, "_tdem_memo", False)
    original = memo._tdem_original
    same = []

    def spy(ctx, node):
        s = memo(ctx, node)
        same.append(s == original(ctx, node))
        return s

    ASTTransformerContext.get_pos_info = spy
    try:
        cls = _make_class()
        for _ in range(2):
            cls().busy(0.5)
    finally:
        ASTTransformerContext.get_pos_info = memo
    assert len(same) > 40 and all(same)


def test_compile_errors_read_as_without_the_memo():
    runtime.ensure()
    from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext

    memo = ASTTransformerContext.get_pos_info

    def messages():
        cls, out = _make_class(), []
        for _ in range(2):
            with pytest.raises(ti.TaichiCompilationError) as e:
                cls().faulty()
            out.append(str(e.value))
        return out

    with_memo = messages()
    ASTTransformerContext.get_pos_info = memo._tdem_original
    try:
        without = messages()
    finally:
        ASTTransformerContext.get_pos_info = memo
    assert with_memo == without
    lines = with_memo[0].splitlines()
    k = next(k for k, ln in enumerate(lines) if "undefined_name" in ln)
    assert "in faulty" in with_memo[0] and "^" in lines[k + 1]
