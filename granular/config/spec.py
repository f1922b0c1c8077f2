"""Every key a scene config may hold. SI units throughout."""
from .schema import REQUIRED, Field, ListOf, Section


SIZE = Section("size", "The size distribution of a body group (or give `radius` for equal bodies).", [
    Field("distribution", "choice", "how radii are drawn", "mono",
          choices=("mono", "bi", "uniform", "lognormal")),
    Field("value", "float|null", "radius of every body (mono)", None, "m", minimum=0,
          exclusive_minimum=True),
    Field("small", "float|null", "small radius (bi)", None, "m", minimum=0,
          exclusive_minimum=True),
    Field("large", "float|null", "large radius (bi)", None, "m", minimum=0,
          exclusive_minimum=True),
    Field("large_fraction", "float", "fraction of large bodies by number (bi)", 0.5,
          minimum=0, maximum=1),
    Field("min", "float|null", "smallest radius (uniform; lower clip for lognormal)", None, "m",
          minimum=0, exclusive_minimum=True),
    Field("max", "float|null", "largest radius (uniform; upper clip for lognormal)", None, "m",
          minimum=0, exclusive_minimum=True),
    Field("median", "float|null", "median radius (lognormal)", None, "m", minimum=0,
          exclusive_minimum=True),
    Field("sigma", "float", "standard deviation of ln(radius) (lognormal)", 0.1, minimum=0),
])

REGION = Section("region", "Where a group is placed; default: the container's interior.", [
    Field("lower", "vector|", "lower corner", None, "m"),
    Field("upper", "vector|", "upper corner", None, "m"),
])

MATERIAL = Section("materials", "", [
    Field("name", "str", "name bodies and walls refer to"),
    Field("friction", "float", "Coulomb friction coefficient mu", 0.5, minimum=0),
    Field("density", "float", "mass density (2D: per unit depth, kg/m^2)", 2500.0, "kg/m^3",
          minimum=0, exclusive_minimum=True),
    Field("youngs_modulus", "float", "Young's modulus E (Hertz-Mindlin contacts of the penalty "
          "DEM peers, `granular compare`; default: glass)", 63e9, "Pa", minimum=0,
          exclusive_minimum=True),
    Field("poisson_ratio", "float", "Poisson ratio nu (peers' Hertz-Mindlin contacts; default: "
          "glass)", 0.22, minimum=0, maximum=0.5),
    Field("restitution", "float", "normal coefficient of restitution e of a pair (the smaller "
          "of the two materials' values); the peers' viscous damping is set from it (they take "
          "e >= 0.06); granular uses it only with `effects.restitution: true`", 0.5, minimum=0,
          maximum=1),
    Field("rolling_friction", "float", "rolling-friction coefficient mu_r (Chrono's, a length: "
          "rolling torque <= mu_r times the normal force; YADE's dimensionless eta_r is "
          "mu_r / R); pair: the smaller value; 0: no rolling rows", 0.0, "m", minimum=0),
    Field("cohesion", "float", "adhesive force limit of a contact (a pair separates when "
          "pulled with more); pair: the smaller value; 0: dry", 0.0, "N", minimum=0),
])

DRAG = Section("drag", "Fluid drag on every body (a body force; 0: off).", [
    Field("viscosity", "float", "fluid viscosity eta: linear Stokes drag 6 pi eta R v", 0.0,
          "Pa s", minimum=0),
    Field("fluid_density", "float", "fluid density rho_f: quadratic drag 1/2 rho_f C_d A |v| v "
          "(A = pi R^2; 2D: 2 R per unit depth)", 0.0, "kg/m^3", minimum=0),
    Field("drag_coefficient", "float", "C_d of the quadratic drag", 0.47, minimum=0),
])

EFFECTS = Section("effects", "Optional physics of granular's scheme; each is off (and costs "
                  "nothing) unless asked for. Rolling resistance and cohesion are on where a "
                  "material pair has a non-zero coefficient.", [
    Field("restitution", "bool", "Poisson-type restitution (docs/effects.md) with the "
          "materials' `restitution` e (false: fully inelastic contacts, the paper's scheme)",
          False),
    Field("bounce_speed", "float", "restitution acts on contacts approaching faster than this",
          0.1, "m/s", minimum=0),
    Field("cohesion_range", "float", "cohesion acts on gaps up to this times the smaller "
          "radius", 0.05, minimum=0),
    DRAG,
])

FRICTION_PAIR = Section("friction_pairs", "", [
    Field("a", "str", "first material"),
    Field("b", "str", "second material"),
    Field("friction", "float", "mu of this pair (overrides min(mu_a, mu_b))", minimum=0),
])

BODY_FILE = Section("file", "Where a `kind: file` group's bodies come from: centres and radii "
                    "(and velocities where the file has them) of a packing written before, e.g. "
                    "a settled bed reused across runs and codes (`granular compare` hands the "
                    "peers these same bodies). Formats: **csv**, a header row naming the "
                    "columns `x,y,z` (2D: `x,y`; required), `radius` (else the group's "
                    "`radius`), `vx,vy,vz` and `wx,wy,wz` (2D: `vx,vy`, `w`), one body per "
                    "row, `#` lines skipped; **liggghts**, a LIGGGHTS/LAMMPS data file of "
                    "atom_style granular or sphere (Atoms lines `id type diameter density x y "
                    "z`, optional image flags; an optional Velocities section `id vx vy vz wx "
                    "wy wz`; bodies ordered by atom id; the per-atom density is not used: "
                    "masses come from the group's material); **trajectory**, a granular "
                    "trajectory.h5 (read by granular.io.hdf5), the bodies of one frame with "
                    "their velocities. Numbers are taken as written: a run started from a file "
                    "begins at exactly its positions.", [
    Field("path", "str", "the file; a relative path is taken from the config file's "
          "directory (from the working directory for a config given as a mapping)", None),
    Field("format", "choice", "auto: from the suffix (.csv; .data, .dat: liggghts; .h5, "
          ".hdf5: trajectory)", "auto", choices=("auto", "csv", "liggghts", "trajectory")),
    Field("frame", "int", "frame of a trajectory.h5 (negative: from the end; -1 the last)", -1),
])

BODY_GROUP = Section("bodies", "", [
    Field("kind", "choice", "lattice: rows from the region's floor up; random: random "
          "non-overlapping; pour: random in the region (put it high) and let it fall during "
          "`settle`; single: one body at `position`; file: the bodies of `file.path`",
          choices=("lattice", "random", "pour", "single", "file")),
    Field("count", "int", "number of bodies (lattice, random, pour; a file group: as many "
          "as the file holds)", 1, minimum=1, maximum=100_000_000),
    Field("radius", "float|null", "radius of every body (shorthand for size: mono)", None, "m",
          minimum=0, exclusive_minimum=True),
    SIZE,
    REGION,
    Field("position", "vector|", "centre of a single body", None, "m"),
    Field("velocity", "vector|", "initial velocity of every body of the group (a file "
          "group: instead of the file's)", None, "m/s"),
    Field("material", "str", "material name", "default"),
    Field("spacing_factor", "float", "lattice spacing over the largest diameter", 1.05,
          minimum=1.0),
    BODY_FILE,
])

CONTAINER = Section("container", "The walls around the bodies.", [
    Field("kind", "choice", "box: axis-aligned planes; floor: one plane at the region's "
          "bottom; none: no walls", "box", choices=("box", "floor", "none")),
    Field("lower", "vector|", "lower corner", None, "m"),
    Field("upper", "vector|", "upper corner", None, "m"),
    Field("open_top", "bool", "leave out the lid", True),
    Field("material", "str", "material of the walls", "default"),
])

DRIVE = Section("drive", "How the container moves (all its walls as one rigid body).", [
    Field("kind", "choice", "none; sinusoidal: A sin(2 pi f t); tapping: one sine period, "
          "then `pause` seconds at rest, repeated", "none",
          choices=("none", "sinusoidal", "tapping")),
    Field("direction", "choice", "vertical (last axis) or horizontal (first axis)",
          "vertical", choices=("vertical", "horizontal")),
    Field("amplitude", "float|null", "displacement amplitude A (or give `gamma`)", None, "m",
          minimum=0),
    Field("gamma", "float|null", "peak acceleration over g, Gamma = A (2 pi f)^2 / g "
          "(instead of `amplitude`)", None, minimum=0),
    Field("frequency", "float", "f", 1.0, "Hz", minimum=0, exclusive_minimum=True),
    Field("pause", "float", "rest between taps (tapping)", 0.0, "s", minimum=0),
    Field("start", "float|null", "time the drive starts; default: the end of `settle`", None,
          "s", minimum=0),
])

SETTLE = Section("settle", "A first phase with the drive off, for poured or loose packs to come "
                 "to rest. It is part of the run: time and frames are continuous.", [
    Field("duration", "float", "length of the settling phase", 0.0, "s", minimum=0),
])

SOLVER = Section("solver", "The QP solver of eq. (16) (docs/solvers.md). Each solver has its "
                 "own tolerance, iteration limit and retry; null keeps the solver's own.", [
    Field("name", "choice", "auto: chosen by dimension and effects (the dual solver; in 3D, "
          "either cone, at the shaken bed's measured knee unless a tolerance is set: 3e-3 x "
          "min(1, (1/300 s) / run.step_size), 1e-3 at h = 10 ms, on the exact cone its "
          "friction rows at 3x that; 1e-5 in 2D and with rolling resistance in 3D; Clarabel "
          "for 2D rolling resistance, 2-4x faster there; qp/auto.py); gauss_seidel: "
          "projected Gauss-Seidel with exact local solves (eq. 16 or 18); dual: matrix-free "
          "accelerated projected gradient on the dual (eq. 16 or 18); osqp: OSQP on the "
          "polyhedral QP (eq. 16); clarabel: "
          "interior point (eq. 16 or 18, the accuracy reference); interior_point: matrix-free "
          "interior point with a CG inner solve (eq. 16 or 18; Newton iterations independent "
          "of stack height)", "auto",
          choices=("auto", "gauss_seidel", "dual", "osqp", "clarabel", "interior_point")),
    Field("tolerance", "float|null", "null: the solver's default. gauss_seidel: largest "
          "contact-velocity change of the last sweep over the step's load speed (1e-2); dual: "
          "relative natural-map residual (1e-5); osqp: eps_abs = eps_rel (1e-6); clarabel: "
          "gap and feasibility (1e-8); interior_point: relative natural-map residual (1e-6)",
          None, minimum=0, exclusive_minimum=True),
    Field("friction_tolerance", "float|null", "dual (also as auto's choice), exact cone: the "
          "relative natural-map residual its friction rows must meet, where the normal rows "
          "meet `tolerance`. null: auto on the 3D exact cone 3 x its tolerance (the friction "
          "rows converge last, and 3x leaves what the shaken-bed study reads within its "
          "reading: docs/solvers.md), dual by name the same as `tolerance`; other solvers "
          "ignore it", None, minimum=0, exclusive_minimum=True),
    Field("max_iterations", "int|null", "null: the solver's default. A step short of the "
          "tolerance is retried once, longer: gauss_seidel 300 sweeps, then 2 x 300 more; "
          "dual 5000, then 5 x 5000 from its best iterate; osqp 20000, then 10 x 20000; "
          "clarabel 200, then 5 x 200; interior_point 50, then 4 x 50 (or until no 10% gain in "
          "10); at most (2^31 - 1) / 10, so that OSQP's 10x retry fits its 32-bit count", None,
          minimum=1, maximum=(2**31 - 1) // 10),
    Field("threads", "int", "threads of the solver's kernels: dual (also as auto's choice) "
          "on the exact cone runs its block kernels on this many of numba's threads for "
          "problems of 20000 contacts or more (about 5000 spheres; smaller ones stay serial); "
          "other solvers ignore it. At most NUMBA_NUM_THREADS (numba's default: the cores). "
          "Pays only where the cores are otherwise idle, and by machine: 1.8-1.9x on 2 "
          "threads at 10^4 spheres on one, 1.1-1.2x at 10^5 and none below on a faster one, "
          "best there under NUMBA_THREADING_LAYER=omp (docs/solvers.md, Threads)", 1,
          minimum=1),
    Field("fallback", "choice", "solver for a step still unsolved after the retry (its "
          "status in log.jsonl then reads `fallback clarabel: ...`); none: no fallback",
          "clarabel", choices=("clarabel", "none")),
])

DOMAIN = Section("domain", "A box every body centre must stay in; a step that would take a "
                 "body out stops the run, naming the body and the step, after writing a "
                 "checkpoint. Default: the container box grown by its own size on every side "
                 "(no check for a floor or no container).", [
    Field("lower", "vector|", "lower corner", None, "m"),
    Field("upper", "vector|", "upper corner", None, "m"),
])

RUN = Section("run", "Time stepping.", [
    Field("step_size", "float", "h", REQUIRED, "s", minimum=0, exclusive_minimum=True),
    Field("duration", "float", "simulated time, settle included", REQUIRED, "s", minimum=0,
          exclusive_minimum=True),
    Field("epsilon", "float|null", "active-set margin of eq. (15); default: a quarter of the "
          "median radius", None, "m", minimum=0),
    Field("cone_facets", "int", "facets m of the polyhedral cone in 3D (2D is exact with 2)",
          8, minimum=3),
    Field("cone", "choice", "friction cone: polyhedral (eq. 16, cone_facets rows), exact "
          "(the circular cone of eq. 18; any solver but osqp) or auto: exact in 3D unless "
          "rolling resistance is on (its rows are polyhedral) or the solver is osqp, else "
          "polyhedral (in 2D the two are the same); config.yaml of the run records the one "
          "taken. On a shaken 3D bed the exact cone's steps are 5x cheaper on auto than "
          "the 8 facets' (both at the bed's knee)",
          "auto", choices=("auto", "polyhedral", "exact")),
    Field("friction_model", "choice", "friction law: ccp (the cone complementarity problem of "
          "the paper as it is, which lifts a sliding contact by h mu times its slip speed) or coulomb "
          "(Coulomb's law by a fixed point over it, effects/coulomb.py; a step where it does not "
          "converge keeps the ccp solution and says so in its status)", "ccp",
          choices=("ccp", "coulomb")),
    Field("on_unsolved", "choice", "a step the solver does not solve: warn and go on, or stop",
          "warn", choices=("warn", "raise")),
    Field("seed", "int", "seed of the random generators", 0, minimum=0),
    Field("adaptive_epsilon", "bool", "grow each body's reach by the distance it can travel "
          "this step about the bodies' mean motion, h (|v - v_mean| + h |g|), so no body "
          "tunnels (false: epsilon as given)", True),
    Field("recheck_contacts", "bool", "after the solve, look for the contacts the solved "
          "velocity closes too, and solve the step again with them if one would end it "
          "overlapping (adaptive_epsilon only): a bounce, or a push through a chain, changes "
          "closing speeds within the step (false: the activation by the starting velocity "
          "alone)", True),
    Field("max_recovery_speed", "float|null", "cap on the separation speed of penetrating "
          "contacts (the -Phi/h term of eq. 16); null: uncapped, as in the paper", None,
          "m/s", minimum=0, exclusive_minimum=True),
    Field("overlap_recovery", "float|null", "the share of an overlap a step asks to undo, "
          "-share Phi/h in eq. 16's bound (1: the paper's, the whole overlap in one step); "
          "null: 0.5 for the dual solver in 3D without rolling resistance (a loose solve "
          "leaves overlaps a share of 1 asks back whole in the next step, which then costs "
          "more iterations: docs/solvers.md, \"Overlap recovery\"), else 1; config.yaml of "
          "the run records the one taken", None, minimum=0, exclusive_minimum=True,
          maximum=1),
    Field("decomposition", "vector|", "boxes along each axis of a run over MPI ranks "
          "(`mpiexec -n P granular run`; docs/parallel.md), their product P; null: the grid "
          "whose cut planes have the least area over the bed", None),
    Field("rebalance_every", "int", "in a run over MPI ranks, steps between load checks: the "
          "cut planes move to the bodies' quantiles when the busiest rank holds over 1.25x the "
          "mean (0: never)", 50, minimum=0),
    DOMAIN,
    SOLVER,
])

OUTPUT = Section("output", "What a run writes into its directory.", [
    Field("frame_interval", "float|null", "simulated time between frames; default: duration/100",
          None, "s", minimum=0, exclusive_minimum=True),
    Field("vtk", "bool", "write vtk/frames.pvd and a .vtu per frame", True),
    Field("plots", "bool", "write plots/*.png (postprocess) when the run completes", True),
    Field("checkpoint_frames", "int", "frames between checkpoints (one is also written at "
          "the end and on Ctrl-C or SIGTERM)", 10, minimum=1),
])

PAPER = Section("paper", "Instead of `bodies`: one of the paper's planar examples of sec. 10.1 "
                "(granular/paper), run with both the QP scheme (eq. 16) and the LCP scheme "
                "(Stewart-Trinkle / Anitescu-Potra) at run.step_size over run.duration; the "
                "run directory gets their trajectories side by side as pictures.", [
    Field("example", "choice", "particle (example 1), particle_contact (2), bar (3), "
          "bar_contact (4, Painleve setup), painleve (mu = 5/3); none: a granular scene",
          "none", choices=("none", "particle", "particle_contact", "bar", "bar_contact",
                           "painleve")),
])

ROOT = Section("", "", [
    Field("name", "str", "run name, 1 to 100 letters, digits, - and _ (it names the run "
          "directory; default: the config file's name, other characters as _)", None),
    Field("dim", "choice", "2 (disks, 3 DOF each) or 3 (spheres, 6 DOF each)", choices=(2, 3)),
    Field("gravity", "vector|", "gravity vector; default -9.81 along the last (vertical) axis",
          None, "m/s^2"),
    ListOf("materials", "Materials; `default` always exists (mu 0.5, 2500 kg/m^3) unless "
           "redefined here.", MATERIAL, default=[]),
    ListOf("friction_pairs", "Friction of particular material pairs.", FRICTION_PAIR,
           default=[]),
    ListOf("bodies", "Body groups, placed in order; later groups avoid earlier bodies.",
           BODY_GROUP, default=[]),
    PAPER,
    CONTAINER,
    DRIVE,
    EFFECTS,
    SETTLE,
    RUN,
    OUTPUT,
])
