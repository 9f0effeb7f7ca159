"""Cost of the heat pass against the flow step on a 20k packed bed (the simple-cubic box of
``tdem bench --case scaling``), both timed on the same state in one process.

    PYTHONPATH=$PWD python benchmarks/thermal_overhead.py

Prints the step (one launch per phase), the run's own multi-step mode, one heat pass, and the heat
pass per step (one pass every ``interval`` steps) as a fraction of each.
"""



from sweeps.bench import _timed, cubic_bed
from taichi_dem import Interaction, Material, Plane, Simulation, ThermalModel, ThermalProperties, WallHeat


def main(n: int = 20000, d: float = 0.004) -> None:
    pos, nx, ny = cubic_bed(n, d)  # the bed of `tdem bench`'s scaling case
    bead = Material("bead", 3628.14, 112e9 * 1e-4, 0.28)
    steel = Material("steel", 7800.0, 200e9 * 1e-4, 0.30)
    walls = [Plane((0, 0, 0), (0, 0, 1), "steel", name="floor"), Plane((0, 0, 0), (1, 0, 0), "steel", name="hot"),
             Plane((nx * d, 0, 0), (-1, 0, 0), "steel"), Plane((0, 0, 0), (0, 1, 0), "steel"),
             Plane((0, ny * d, 0), (0, -1, 0), "steel")]
    th = ThermalModel([ThermalProperties("bead", 2.0, 900.0, 112e9), ThermalProperties("steel", 16.0, 500.0, 200e9)],
                      walls=[WallHeat("hot", "temperature", 423.15)], initial_temperature=293.15)
    inter = [Interaction("bead", "bead", 0.5, 0.268, 0.001), Interaction("bead", "steel", 0.5, 0.268, 0.001)]
    sim = Simulation([bead, steel], inter, walls=walls, capacity=n, thermal=th)
    sim.add_particles(pos, 0.5 * d, "bead")
    sim.run(steps=60)
    for _ in range(2):
        step = _timed(lambda: sim.time_phase("step"), 20)
        multi = step
        if sim.execution in ("serial", "threads"):
            multi = _timed(lambda: sim.time_phase("multi", steps=10), 5) / 10
        heat = _timed(lambda: sim.heat.update(sim.grid.pool, th.interval * sim.dt), 10)
        per_step = heat / th.interval
        print(f"{sim.execution}: step {1e3 * step:.3f} ms, multi-step {1e3 * multi:.3f} ms, heat pass "
              f"{1e3 * heat:.3f} ms = {1e3 * per_step:.4f} ms per step (interval {th.interval}); "
              f"overhead {per_step / multi:.3f} of the multi-step, {per_step / step:.3f} of the step")


if __name__ == "__main__":
    main()
