"""The per-material-pair parameter struct the contact laws read."""

import numpy as np
import taichi as ti

from taichi_dem.materials import PairTable


def pair_params_type(fp):
    """Taichi struct type of one material pair's constants, in precision ``fp``.

    Members: ``e_star`` E* [Pa], ``g_star`` G* [Pa], ``beta`` damping ratio (≤ 0),
    ``mu_s`` sliding friction, ``mu_r`` rolling friction, ``eta_r`` rolling damping ratio,
    ``k_coh`` cohesion energy density [J/m³], ``defined`` 1 if an Interaction was given for the pair.
    """
    return ti.types.struct(
        e_star=fp, g_star=fp, beta=fp, mu_s=fp, mu_r=fp, eta_r=fp, k_coh=fp, defined=ti.i32
    )


def fill_pair_field(field, table: PairTable) -> None:
    """Write the constants of ``table`` into a (n_materials, n_materials) struct field, every entry: the pairs
    without an Interaction get zeros (``defined`` 0), whatever the field held before.

    One kernel writes them all, as values of the field's precision: written from Python, each member would
    compile an accessor kernel of its own per field."""
    rows = table.rows()
    n = len(table.materials)
    vals = np.zeros((n, n, len(PairTable.FIELDS)), np.float32 if field.e_star.dtype == ti.f32 else np.float64)
    defined = np.zeros((n, n), np.int32)
    for (i, j), row in rows.items():
        vals[i, j] = [row[k] for k in PairTable.FIELDS]
        defined[i, j] = 1
    _write_pairs(field, vals, defined)


@ti.kernel
def _write_pairs(field: ti.template(), vals: ti.types.ndarray(), defined: ti.types.ndarray()):
    # columns in the order of PairTable.FIELDS
    for i, j in ti.ndrange(vals.shape[0], vals.shape[1]):
        field[i, j].e_star = vals[i, j, 0]
        field[i, j].g_star = vals[i, j, 1]
        field[i, j].beta = vals[i, j, 2]
        field[i, j].mu_s = vals[i, j, 3]
        field[i, j].mu_r = vals[i, j, 4]
        field[i, j].eta_r = vals[i, j, 5]
        field[i, j].k_coh = vals[i, j, 6]
        field[i, j].defined = defined[i, j]
