"""Static scene descriptions: walls, which model terms exist, solver settings.

A ``Scene`` is hashable and compiled into the step: changing it recompiles, and a scene
compiles only the terms it uses (no tangential bond terms without tangential elasticity, no
tangential contact solve without friction, only the walls it lists).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import warnings

from ._checks import check_integer, check_real

__all__ = ["Wall", "Solver", "Scene", "default_bond_forces", "default_bond_damping", "default_solver", "DEFAULT_SOLVERS",
           "MASS_SCALING_MAX", "check_mass_scaling"]

_CASES = ("A", "B")
# Nesterov's iteration on a quadratic stays stable for any momentum while the step times the
# mode's eigenvalue is below 4/3 (the Solver docstring); lambda_max bounds the active rows'.
APGD_STABLE_RELAXATION = 4.0 / 3.0
_METHODS = ("jacobi", "apgd", "chebyshev")
_DERIVATIVES = ("unrolled", "implicit")
_RESTARTS = ("point", "global")
_KERNELS = ("auto", "native", "xla")
_COEFFICIENTS = ("float64", "float32")
_WALL_MULTIPLICITIES = ("all", "closing")
_DTYPES = ("float32", "float64")
_GAP_UNITS = ("d", "zeta0")
_POINTS = (1, 3, 4, 0)
_BOND_FORCES = ("energy", "points")
_CONTACT_LAWS = ("gap", "velocity")
_BOND_DAMPING = ("explicit", "implicit")
_BOND_SPRINGS = ("explicit", "implicit")
# Scene.mass_scaling's largest gain: already at 3 most cells of a case-A grain are scaled
# (benchmarks/RESULTS.md, "Mass scaling"); beyond 4 the grain's inertia would be mostly added.
MASS_SCALING_MAX = 4.0
_BREAKAGE = ("brittle", "smooth")


@dataclasses.dataclass(frozen=True)
class Wall:
    """A rigid plane touching the grain.

    Args:
        name: a label (``"top"``, ``"bottom"``, ...), unique in a scene.
        normal: unit normal pointing into the grain; the wall starts touching the grain
            (at the domain's support plane) unless ``gap`` > 0.
        moving: the wall moves along ``normal`` (into the grain) at ``Params.velocity``;
            otherwise it is fixed.
        gap: initial shift of the wall away from the grain, in units of ``gap_unit``.
        gap_unit: ``"d"`` (the grain's diameter) or ``"zeta0"``: the top-wall displacement at
            the force peak of the same run with every such wall touching, which ``simulate``
            and ``simulate_ensemble`` find by running that unshifted scene first (the paper's
            shifted 4-contact test).
    """

    name: str
    normal: tuple[float, float, float]
    moving: bool = False
    gap: float = 0.0
    gap_unit: str = "d"

    def __post_init__(self):
        n = tuple(float(x) for x in self.normal)
        if len(n) != 3 or not all(math.isfinite(x) for x in n):
            raise ValueError(f"wall {self.name!r}: normal must be 3 finite numbers, got {self.normal!r}")
        length = math.sqrt(sum(x * x for x in n))
        if length == 0:
            raise ValueError(f"wall {self.name!r}: normal must be non-zero")
        object.__setattr__(self, "normal", tuple(x / length for x in n))
        if not (math.isfinite(self.gap) and self.gap >= 0):
            raise ValueError(f"wall {self.name!r}: gap must be a finite number >= 0, got {self.gap!r}")
        if self.gap_unit not in _GAP_UNITS:
            raise ValueError(f"wall {self.name!r}: gap_unit must be one of {_GAP_UNITS}, got {self.gap_unit!r}")
        if self.gap_unit == "zeta0" and self.moving:
            raise ValueError(f"wall {self.name!r}: a moving wall defines zeta0 and cannot be shifted by it")


@dataclasses.dataclass(frozen=True)
class Solver:
    """Projected-Jacobi settings.

    Args:
        max_iter: iteration cap per time step (the loop is fixed-length and freezes once
            converged, so that it vmaps and differentiates). A ``Scene`` given no solver
            takes ``default_solver(case, bond_damping)``, whose settings are the table
            ``DEFAULT_SOLVERS``.
        tol: stop when the relative impulse change ``|P_k+1 - P_k| / |P_k+1|`` falls below it;
            0 (default) runs ``max_iter`` iterations and compiles no stopping test (the
            change falls only ~1/k, a poor test: docs/model.md section 6).
        relaxation: the step is ``relaxation / lambda_max(D^-1 W)`` (D the diagonal of the
            Delassus operator W, scaled by multiplicity, lambda_max that of every row in the
            reference configuration, an upper bound for a step's active rows); must lie in
            (0, 2) for Jacobi to converge on the frictionless problem. APGD's textbook step is
            1 (1 / L); on the frictionless problem its momentum stays stable up to 4/3 (on a
            mode of eigenvalue lambda the iteration's roots stay inside the unit circle for
            every momentum weight while relaxation x lambda / lambda_max < 4/3), and a longer
            step converges the slow global modes faster: at 1.3 case-A runs need half the
            iterations per step they need at 1 (the paired runs that showed it:
            benchmarks/RESULTS.md, "Case A: fewer iterations with a longer step"); above 4/3 APGD warns (case-A runs
            diverge at 1.7). Default: 1.9 for Jacobi, 1.0 for APGD and Chebyshev. With friction a point's
            three rows share the step of its normal row (a scalar per point keeps the fixed points of De Saxce's
            form), while lambda_max is that of each row's own diagonal: the tangential rows
            then step further than 1 / L where their diagonal exceeds the normal one, which
            converges a frictional step faster than the consistent, shorter step
            (benchmarks/RESULTS.md, "One step from a snapshot").
        warm_start: start each step from the previous step's impulses.
        method: ``"apgd"`` (default: Nesterov-accelerated projected gradient with adaptive
            restart, as in Chrono), ``"jacobi"`` (projected Jacobi) or ``"chebyshev"``
            (projected Jacobi with Chebyshev semi-iterative acceleration, as in Wang 2015 for
            position-based dynamics). All are fully parallel; how far each is from converged
            per iteration count: benchmarks/RESULTS.md, "Error against run time".
        spectral_radius: ``"chebyshev"`` only: the estimate rho in (0, 1) of the spectral
            radius of the Jacobi iteration that sets the Chebyshev weights
            ``omega_k+1 = 4 / (4 - rho^2 omega_k)``; too small accelerates little, too close
            to 1 overshoots (the projection keeps the iterates feasible).
        delay: ``"chebyshev"`` only: plain Jacobi iterations before the acceleration starts
            (the active set settles first).
        restart: ``"apgd"`` only: where the momentum is dropped when a step turns against
            the last move, ``"point"`` (default: each contact point on its own, no reduction
            per iteration) or ``"global"`` (O'Donoghue and Candes' gradient restart on the
            whole impulse vector: one reduction per iteration; in case B it converges a step
            several times faster at high iteration counts: benchmarks/RESULTS.md, "One step
            from a snapshot").
        derivative: how derivatives (``fmax_and_grad``) pass through the solve:
            ``"unrolled"`` (default) differentiates every iteration, exact for the iterations
            as run; ``"implicit"`` solves the linearised contact problem at the last iterate
            (the implicit-function derivative, exact when the solve has converged), with the
            same method and iteration count, from the warm start's tangent: cheaper, and
            off by as much as the solve is from converged (``dynamics.solver``; benchmarks/RESULTS.md).
            The values are the same.
        kernel: what runs the iterations on the CPU: ``"native"`` the fused C++ kernel
            (``dynamics.kernel``: one pass over the rows per iteration, 2-3x faster than the
            XLA program, the same iterates to round-off; built on first use with the host's
            C++ compiler; APGD with the point restart or Jacobi, ``tol = 0``, float64, 1, 3
            or 4 points per face), ``"xla"`` the JAX program, ``"auto"`` (default) the kernel
            where it covers the scene and builds, else the JAX program (with a warning when it
            does not build). Derivatives always pass through the JAX iterations, and other
            platforms (GPU) always run the JAX program.
        coefficients: the precision of the contact rows' coefficients in the solve (their
            frames and arms, biases, step sizes, compliances, the dashpot rows' terms):
            ``"float64"`` (default) as the step computed them, in the scene's dtype;
            ``"float32"`` rounded to float32 (relative 6e-8) for the whole solve, while the
            impulses, the velocities and every product and sum stay in the scene's dtype: the
            solve is then that of a problem within 6e-8 of the step's, on every kernel and
            platform, and the fused kernel stores its rows in half the bytes, which is what
            it costs where the rows stream from memory (N >= 2000 on one CPU core; the
            speed-up and how far the results move: benchmarks/RESULTS.md). A deviation for
            speed, off by default.
        wall_multiplicity: how the points of one cell on one wall share the step: the step of
            each is divided by ``"all"`` (the field's default; case A's default solver takes
            "closing": ``DEFAULT_SOLVERS``) the number of the cell's points on that wall
            (every surface vertex within the wall's window), or by ``"closing"`` the number of
            those that can close within the step (``dynamics.solver.closing_wall_points``: gap
            at most ``CLOSING_MARGIN`` theta dt times the larger of the loading speed and the
            point's approach speed under the free motion),
            whose step then uses the largest of its three rows' diagonals where the wall has
            friction (the normal's alone would step the tangential rows past stability). The
            problem and its solution are the same; "closing" only converges the few loaded
            points of a cell faster (benchmarks/RESULTS.md, "The wall points' multiplicity").
    """

    max_iter: int = 100
    tol: float = 0.0
    relaxation: float | None = None
    warm_start: bool = True
    method: str = "apgd"
    spectral_radius: float = 0.9999
    delay: int = 5
    derivative: str = "unrolled"
    restart: str = "point"
    kernel: str = "auto"
    coefficients: str = "float64"
    wall_multiplicity: str = "all"

    def __post_init__(self):
        if self.method not in _METHODS:
            raise ValueError(f"solver method must be one of {_METHODS}, got {self.method!r}")
        if self.derivative not in _DERIVATIVES:
            raise ValueError(f"solver derivative must be one of {_DERIVATIVES}, got {self.derivative!r}")
        if self.restart not in _RESTARTS:
            raise ValueError(f"solver restart must be one of {_RESTARTS}, got {self.restart!r}")
        if self.kernel not in _KERNELS:
            raise ValueError(f"solver kernel must be one of {_KERNELS}, got {self.kernel!r}")
        if self.coefficients not in _COEFFICIENTS:
            raise ValueError(f"solver coefficients must be one of {_COEFFICIENTS}, got {self.coefficients!r}")
        if self.wall_multiplicity not in _WALL_MULTIPLICITIES:
            raise ValueError(f"solver wall_multiplicity must be one of {_WALL_MULTIPLICITIES}, "
                             f"got {self.wall_multiplicity!r}")
        if self.relaxation is None:
            object.__setattr__(self, "relaxation", 1.9 if self.method == "jacobi" else 1.0)
        check_integer("solver max_iter", self.max_iter, 1)
        check_real("solver tol", self.tol, low=0.0, low_open=False)
        check_real("solver relaxation", self.relaxation, low=0.0, high=2.0)
        if self.method == "apgd" and self.relaxation > APGD_STABLE_RELAXATION:
            warnings.warn(f"APGD with relaxation {self.relaxation:g} > 4/3 lies outside the step's stability bound: "
                          "a run may diverge, or break its grain without a non-finite number (benchmarks/RESULTS.md, "
                          "\"Case A: fewer iterations with a longer step\")", RuntimeWarning, stacklevel=3)
        check_real("solver spectral_radius", self.spectral_radius, low=0.0, high=1.0)
        check_integer("solver delay", self.delay, 0)


@dataclasses.dataclass(frozen=True)
class Scene:
    """What is simulated (static): walls, model terms, contact points, solver, precision.

    Args:
        walls: the walls (``simulate`` needs one of them moving; a scene without walls is
            free dynamics, for tests).
        case: ``"A"`` or ``"B"``, the paper's material case that ``Params()`` defaults follow.
        bond_tangential: bonds have tangential springs/dashpots and break in shear (case A).
        bond_forces: ``"energy"``: forces and moments are the exact gradient of the bond
            energy (the frame turns with the pair's mean rotation) and the dashpots act on the
            stretch rates: conservative and angular-momentum conserving; the frame then
            resists the rotation of a cell about its seed. ``"points"`` (the paper's wording):
            the forces act at the cohesion points only, so each cell turns freely about its
            seed (only the face contacts stop it); with tangential springs the couple of a bond
            about the pair does not vanish, so the bonds conserve neither energy nor angular
            momentum, and in case A the scheme creates energy, up to many times the walls'
            work by the peak. Default (None): ``default_bond_forces``: "energy" in case A,
            "points" in case B (without tangential springs "points" conserves energy to 0.3 %
            of the work; the measurements: benchmarks/RESULTS.md, "Bond forces in case A").
        bond_damping: ``"explicit"`` (the paper's scheme: the dashpots act with the
            start-of-step velocities, and the per-bond critical damping then bounds dt well
            below the undamped limit) or ``"implicit"``: the dashpot impulses
            ``-dt eta U+`` use the end-of-step velocities (with ``bond_forces="energy"``, the
            end-of-step stretch rates) and are solved with the contact impulses
            (unconstrained rows of the same solve), so only the springs limit dt. Default
            (None): ``default_bond_damping``: implicit in both cases (the measurements that
            chose it: benchmarks/RESULTS.md, "Error against run time" for case A, "Case B:
            time step and iterations" for case B, where the explicit scheme stays available).
        bond_springs: ``"explicit"`` (default, also for None; the paper's scheme: the spring forces of a step
            are those of the configuration where it is posed, so the stiffest bond mode bounds
            dt) or ``"implicit"`` (linearly implicit: the springs' stiffness along the bond
            rows, ``k theta dt``, joins the dashpot coefficient of the implicit bond rows, so
            the spring impulse of a step is taken at the end-of-step configuration linearised
            about the posed one: backward Euler for the springs at theta = 1, stable at any
            dt, with numerical damping of the modes faster than 1 / dt, once the solve has
            converged: a step cut short by the iteration cap is partly explicit). Needs
            ``bond_damping="implicit"``, and with tangential springs ``bond_forces="energy"``;
            dt is then not bounded by the springs: its limit (``dt_limit``) is
            ``prepare.IMPLICIT_SPRINGS_STEP`` times their explicit limit, an accuracy bound.
        bond_breakage: ``"brittle"`` (default, the paper's model: a bond breaks at once when
            a component reaches its strength) or ``"smooth"``: a damage variable D rises from
            0 to 1 over a load-to-strength ratio ``1 +- Params.break_width / 2`` (smoothstep,
            irreversible) and scales the bond's forces by ``1 - D`` (for derivatives with
            respect to the strengths; converges to the brittle model as the width shrinks).
        cell_friction: Coulomb friction between cells (case B); else frictionless.
        wall_friction: Coulomb friction between cells and walls (both cases).
        points_per_face: contact points per cell-cell face: 4 (the largest-area quadrilateral
            of the face's vertices), 3 (largest triangle), 1 (the centroid) or 0 (every vertex).
        wall_window: cell vertices on the grain's surface within this gap (units of d) of a
            wall are its contact candidates.
        theta: Moreau-Jean parameter in [0.5, 1]: contact gaps and bond forces are evaluated
            at ``q + (1 - theta) dt v`` and positions advance by ``theta dt v+`` from there.
        contact_law: ``"gap"`` (default): the end-of-step gap stays >= 0 (drift-free;
            inelastic impacts need theta = 1) or ``"velocity"``: Moreau's velocity-level law
            (inelastic for any theta; overlaps are not corrected). See ``dynamics.solver``.
        contact_correction: with the gap law, the fraction of an overlap removed per step,
            in (0, 1].
        contact_stiffness: None (default): rigid cell-cell contacts. A number kappa > 0:
            compliant (regularised) ones, the points of a face together as stiff as kappa
            times the face's bond normal stiffness k_n = k_n* S / l0; solved implicitly in the
            same solve (a compliance term on each row), so dt is not reduced; kappa -> infinity
            recovers the rigid model. Wall contacts stay rigid. Needs the gap law.
        mass_scaling: 1 (default): the cells' masses as the tessellation gives them. A number
            s in (1, ``MASS_SCALING_MAX``]: the cells whose own bond frequency is highest are
            made heavier (mass and inertia, about the same centroid) until the explicit
            stability limit, and so the default step, is at least s times the faithful one
            (``model.mass_scaling``; ``model.prepare.host_model``'s info says how many cells and
            how much mass, and the result's ``dt`` and ``dt_limit`` are the scaled model's).
            Fewer steps for the same loading, at the cost of the added inertia; a deviation
            for speed (how many cells, how much mass and how far Fmax and delta_crit move:
            benchmarks/RESULTS.md, "Mass scaling"). The masses are chosen once on the host from
            the run's parameters; derivatives (``fmax_and_grad``) hold them fixed.
        solver: contact-solver settings; default ``default_solver(case, bond_damping, bond_springs)``: APGD
            with the settings of ``DEFAULT_SOLVERS`` (case B's frictional network
            needs several times case A's; benchmarks/RESULTS.md, "Error against run time").
        gravity: a body acceleration (units of d / tau^2), or None (the paper's scenes: no
            gravity term is compiled).
        dtype: ``"float64"`` or ``"float32"`` (state stored as displacements from the
            reference configuration, so float32 keeps its precision).
    """

    walls: tuple[Wall, ...]
    case: str = "A"
    bond_tangential: bool = True
    bond_forces: str | None = None
    bond_damping: str | None = None
    bond_springs: str | None = None
    bond_breakage: str = "brittle"
    cell_friction: bool = False
    wall_friction: bool = True
    points_per_face: int = 4
    wall_window: float = 0.05
    theta: float = 1.0
    contact_law: str = "gap"
    contact_correction: float = 0.2
    contact_stiffness: float | None = None
    mass_scaling: float = 1.0
    solver: Solver | None = None
    gravity: tuple[float, float, float] | None = None
    dtype: str = "float64"

    def __post_init__(self):
        walls = tuple(self.walls)
        object.__setattr__(self, "walls", walls)
        names = [w.name for w in walls]
        if len(set(names)) != len(names):
            raise ValueError(f"wall names must be unique, got {names}")
        _check_case(self.case)
        if self.bond_forces is None:
            object.__setattr__(self, "bond_forces", default_bond_forces(self.case))
        if self.bond_forces not in _BOND_FORCES:
            raise ValueError(f"bond_forces must be one of {_BOND_FORCES}, got {self.bond_forces!r}")
        if self.bond_damping is None:
            object.__setattr__(self, "bond_damping", default_bond_damping(self.case))
        if self.bond_damping not in _BOND_DAMPING:
            raise ValueError(f"bond_damping must be one of {_BOND_DAMPING}, got {self.bond_damping!r}")
        if self.bond_springs is None:
            object.__setattr__(self, "bond_springs", "explicit")
        if self.bond_springs not in _BOND_SPRINGS:
            raise ValueError(f"bond_springs must be one of {_BOND_SPRINGS}, got {self.bond_springs!r}")
        if self.bond_springs == "implicit" and self.bond_damping != "implicit":
            raise ValueError("bond_springs='implicit' needs bond_damping='implicit' (the springs join the "
                             f"dashpots' rows of the contact solve), got bond_damping={self.bond_damping!r}")
        if self.bond_springs == "implicit" and self.bond_forces == "points" and self.bond_tangential:
            # Those rows are the seeds' relative velocity along the frame, not the stretch rates:
            # the stiffness on them would drag a rigidly turning pair.
            raise ValueError("bond_springs='implicit' with tangential springs needs bond_forces='energy' "
                             "(its rows are the stretch rates), got bond_forces='points'")
        if self.solver is None:
            object.__setattr__(self, "solver", default_solver(self.case, self.bond_damping, self.bond_springs))
        elif not isinstance(self.solver, Solver):
            raise ValueError(f"solver must be a Solver (or None for the case's default), got {self.solver!r}")
        if self.bond_breakage not in _BREAKAGE:
            raise ValueError(f"bond_breakage must be one of {_BREAKAGE}, got {self.bond_breakage!r}")
        if self.points_per_face not in _POINTS:
            raise ValueError(f"points_per_face must be one of {_POINTS} (0 = every vertex), got {self.points_per_face!r}")
        if not (math.isfinite(self.wall_window) and self.wall_window > 0):
            raise ValueError(f"wall_window must be a finite number > 0, got {self.wall_window!r}")
        object.__setattr__(self, "mass_scaling", check_mass_scaling(self.mass_scaling))
        if not (0.5 <= self.theta <= 1.0):
            raise ValueError(f"theta must lie in [0.5, 1], got {self.theta!r}")
        if not (0 < self.contact_correction <= 1):
            raise ValueError(f"contact_correction must lie in (0, 1], got {self.contact_correction!r}")
        if self.contact_law not in _CONTACT_LAWS:
            raise ValueError(f"contact_law must be one of {_CONTACT_LAWS}, got {self.contact_law!r}")
        if self.contact_stiffness is not None:
            k = self.contact_stiffness
            if not (isinstance(k, (int, float)) and math.isfinite(k) and k > 0):
                raise ValueError(f"contact_stiffness must be None (rigid) or a finite number > 0, got {k!r}")
            if self.contact_law != "gap":
                raise ValueError("contact_stiffness (compliant contacts) needs contact_law='gap', "
                                 f"got contact_law={self.contact_law!r}")
        if self.gravity is not None:
            g = tuple(float(x) for x in self.gravity)
            if len(g) != 3 or not all(math.isfinite(x) for x in g):
                raise ValueError(f"gravity must be None or 3 finite numbers, got {self.gravity!r}")
            object.__setattr__(self, "gravity", g)
        if self.dtype not in _DTYPES:
            raise ValueError(f"dtype must be one of {_DTYPES}, got {self.dtype!r}")

    @classmethod
    def diametral(cls, case: str = "A", **overrides) -> "Scene":
        """Two contacts: the top wall (touching at y = +d/2, moving in -y) and the fixed bottom
        wall (y = -d/2). ``case`` sets the model terms of the paper's case A or B."""
        walls = (Wall("top", (0.0, -1.0, 0.0), moving=True), Wall("bottom", (0.0, 1.0, 0.0)))
        return cls(walls=walls, **{**case_terms(case), **overrides})

    @classmethod
    def three_contacts(cls, alpha: float, case: str = "A", gap: float = 0.0, gap_unit: str = "d",
                       **overrides) -> "Scene":
        """Three contacts (the paper's drop-weight geometry): the top wall (moving in -y) and
        two fixed lateral walls ``"right"`` and ``"left"`` touching the prism at
        ``(+-R sin alpha, -R cos alpha)``, their normals pointing at the axis.

        Args:
            alpha: half angle between the lateral contacts, in [0, pi/2) (radians); at 0 both
                lateral walls are the bottom plane (the diametral test with the bottom force
                split between them).
            gap: lateral walls shifted away from the grain by this distance, in units of
                ``gap_unit`` (``"d"`` or ``"zeta0"``, see ``Wall``).
        """
        _check_alpha(alpha, 0.0, "three_contacts")
        walls = (Wall("top", (0.0, -1.0, 0.0), moving=True),) + _laterals(alpha, gap, gap_unit)
        return cls(walls=walls, **{**case_terms(case), **overrides})

    @classmethod
    def four_contacts(cls, alpha: float = math.pi / 4, case: str = "A", gap: float = 0.0,
                      gap_unit: str = "d", **overrides) -> "Scene":
        """Four contacts: top (moving), bottom (fixed) and the two lateral walls of
        ``three_contacts`` at ``alpha`` in (0, pi/2), optionally shifted away by ``gap`` in
        units of ``gap_unit``: ``"d"``, or ``"zeta0"`` as in the paper (the top displacement at
        the peak of the unshifted run, found by running it first)."""
        _check_alpha(alpha, None, "four_contacts")
        walls = ((Wall("top", (0.0, -1.0, 0.0), moving=True), Wall("bottom", (0.0, 1.0, 0.0)))
                 + _laterals(alpha, gap, gap_unit))
        return cls(walls=walls, **{**case_terms(case), **overrides})

    def replace(self, **changes) -> "Scene":
        """A copy with ``changes``. A new ``case`` brings its model terms (``case_terms``), and
        bond forces, bond damping or solver equal to its default follows the fields it depends
        on (case, bond damping, bond springs), except for the fields that ``changes`` names."""
        if changes.get("case", self.case) != self.case:
            changes = {**case_terms(changes["case"]), **changes}
        defaults = {}
        if self.bond_forces == default_bond_forces(self.case):
            defaults["bond_forces"] = None
        if self.bond_damping == default_bond_damping(self.case):
            defaults["bond_damping"] = None
        if self.solver == default_solver(self.case, self.bond_damping, self.bond_springs):
            defaults["solver"] = None
        return dataclasses.replace(self, **{**defaults, **changes})

    @property
    def wall_names(self) -> tuple[str, ...]:
        return tuple(w.name for w in self.walls)

    @property
    def loading_wall(self) -> int | None:
        """The index of the loading (first moving) wall; None if no wall moves."""
        return next((i for i, wall in enumerate(self.walls) if wall.moving), None)

    @property
    def gaps_in_zeta0(self) -> bool:
        """Some wall's gap is in units of zeta0: a run of this scene needs ``unshifted()`` first."""
        return any(w.gap_unit == "zeta0" for w in self.walls)

    def unshifted(self) -> "Scene":
        """The scene that defines zeta0: every wall shifted in units of zeta0 touching."""
        return self.replace(walls=tuple(dataclasses.replace(w, gap=0.0, gap_unit="d") if w.gap_unit == "zeta0"
                                        else w for w in self.walls))

    def with_zeta0(self, zeta0: float) -> "Scene":
        """This scene with the gaps in units of zeta0 converted to d, given ``zeta0`` (in d)."""
        if not (isinstance(zeta0, (int, float)) and math.isfinite(zeta0) and zeta0 > 0):
            raise ValueError(f"zeta0 must be a finite number > 0 (units of d), got {zeta0!r}")
        return self.replace(walls=tuple(dataclasses.replace(w, gap=w.gap * float(zeta0), gap_unit="d")
                                        if w.gap_unit == "zeta0" else w for w in self.walls))


def _check_case(case):
    if case not in _CASES:
        raise ValueError(f"case must be one of {_CASES}, got {case!r}")


# The default bond forces per case (benchmarks/RESULTS.md, "Bond forces in case A").
_CASE_FORCES = {"A": "energy", "B": "points"}
# The default bond damping per case (benchmarks/RESULTS.md, "Error against run time" for case
# A; "Case B: time step and iterations" for B: on eight paired seeds at N = 500 the implicit
# dashpots are within the round-off scatter of the explicit scheme on Fmax at 8.5x fewer
# iteration-steps).
_CASE_DAMPING = {"A": "implicit", "B": "implicit"}
# The default solver's settings per (case, bond scheme), Solver fields over their own defaults
# (APGD): the one home of these choices, made on paired-seed ensembles (benchmarks/RESULTS.md,
# "Error against run time"; "Case A: fewer iterations with a longer step" for case A's
# relaxation 1.3; "The wall points' multiplicity" for its closing wall points and its 70
# iterations, with which mean Fmax is within 0.15 % and mean delta_crit within 1.5 % of APGD 200
# at relaxation 1 at N = 500 and 2000, alpha = 0 and 60 deg, at 0.35x its iteration-steps). The key's scheme is the bond damping, or "implicit springs"
# (Scene.bond_springs, whose stiff bond rows need more iterations at their longer step: RESULTS.md,
# "Implicit springs").
DEFAULT_SOLVERS = {("A", "implicit"): {"max_iter": 70, "relaxation": 1.3, "wall_multiplicity": "closing"},
                   ("A", "explicit"): {"max_iter": 100},
                   ("B", "implicit"): {"max_iter": 500}, ("B", "explicit"): {"max_iter": 1000},
                   ("A", "implicit springs"): {"max_iter": 400}, ("B", "implicit springs"): {"max_iter": 800}}


def default_bond_forces(case: str) -> str:
    """The case's default bond-force model: the energy form in case A (the points form creates
    energy with tangential springs), the points form (the paper's wording) in case B."""
    _check_case(case)
    return _CASE_FORCES[case]


def default_bond_damping(case: str) -> str:
    """The case's default bond damping: implicit dashpots in both cases ("explicit", the
    paper's scheme, is the faithful alternative)."""
    _check_case(case)
    return _CASE_DAMPING[case]


def check_mass_scaling(value) -> float:
    """``value`` as a float if it is a valid ``Scene.mass_scaling`` (a number in [1,
    ``MASS_SCALING_MAX``]), else a ValueError naming it and the range."""
    if not (isinstance(value, numbers.Real) and not isinstance(value, bool) and 1.0 <= value <= MASS_SCALING_MAX):
        raise ValueError(f"mass_scaling must be a number in [1, {MASS_SCALING_MAX:g}] (1: the faithful masses), "
                         f"got {value!r}")
    return float(value)


def default_solver(case: str, bond_damping: str | None = None, bond_springs: str | None = None,
                   **settings) -> Solver:
    """The default contact solver of a case, bond damping (None: the case's default) and bond
    springs: APGD with the settings of ``DEFAULT_SOLVERS``; ``settings`` (Solver
    fields) override it; None: each field's default. The table's relaxation and wall multiplicity
    are APGD's tuning: a ``method`` other than APGD takes its own defaults."""
    _check_case(case)
    damping = default_bond_damping(case) if bond_damping is None else bond_damping
    if damping not in _BOND_DAMPING:
        raise ValueError(f"bond_damping must be one of {_BOND_DAMPING}, got {damping!r}")
    bond_springs = "explicit" if bond_springs is None else bond_springs
    if bond_springs not in _BOND_SPRINGS:
        raise ValueError(f"bond_springs must be one of {_BOND_SPRINGS}, got {bond_springs!r}")
    scheme = "implicit springs" if bond_springs == "implicit" else damping
    table = DEFAULT_SOLVERS[(case, scheme)]
    if settings.get("method", "apgd") != "apgd":
        table = {k: v for k, v in table.items() if k not in ("relaxation", "wall_multiplicity")}
    return Solver(**{**table, **settings})


def case_terms(case: str) -> dict:
    """The model terms of the paper's cases: A = tangential elasticity and frictionless cells;
    B = no tangential elasticity (nor shear breakage) and friction between cells."""
    _check_case(case)
    if case == "A":
        return dict(case="A", bond_tangential=True, cell_friction=False, wall_friction=True)
    return dict(case="B", bond_tangential=False, cell_friction=True, wall_friction=True)


def _check_alpha(alpha, low_closed, scene):
    ok = isinstance(alpha, (int, float)) and math.isfinite(alpha) and alpha < math.pi / 2
    ok = ok and (alpha >= 0 if low_closed is not None else alpha > 0)
    if not ok:
        interval = "[0, pi/2)" if low_closed is not None else "(0, pi/2)"
        note = "" if low_closed is not None else " (at 0 the lateral walls would be the bottom wall)"
        raise ValueError(f"{scene}: alpha must lie in {interval} radians, got {alpha!r}{note}")


def _laterals(alpha: float, gap: float, gap_unit: str) -> tuple[Wall, Wall]:
    s, c = math.sin(alpha), math.cos(alpha)
    return Wall("right", (-s, c, 0.0), gap=gap, gap_unit=gap_unit), Wall("left", (s, c, 0.0), gap=gap, gap_unit=gap_unit)
