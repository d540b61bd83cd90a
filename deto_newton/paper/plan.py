"""Every run of the paper's Section 3 as sweep tasks: the optimisations and the
cross-evaluations "optimised for A, evaluated with B".

- three_support_top (Fig. 4–5): lin and weak, each as the base case (the quasi-static path),
  without the filter, and with the paper's damped-dynamics ramp (FIRE at Table 2's rate, the
  paper's own base; DESIGN.md: the quasi-static path is the limit of slower ramps, which is
  what Fig. 4c's "slower" case approaches); both base designs evaluated with lin and weak (Fig. 5).
- three_support_settlement (Fig. 7–9) and doubly_fixed_beam (Fig. 11–13): lin, weak, weak_c,
  weak_t, and every design evaluated with every one of the four (the 4×4 grids of Fig. 9, 13).
- the geometry the paper's text leaves open, for three_support_top: its plate width, its
  support widths and its lattice (the domain's size at D = 1 mm), each at three values.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..sweep import Task

TOP, SETTLEMENT, BEAM = "three_support_top", "three_support_settlement", "doubly_fixed_beam"
TOP_MATERIALS = ("lin", "weak")
GRID_MATERIALS = ("lin", "weak", "weak_c", "weak_t")
PLATE_WIDTHS_MM = (4.5, 9.0, 18.0)  # three_support_top's plate, DESIGN.md: 9 mm (40 <= x <= 49 of 89 mm)
SUPPORT_WIDTHS_MM = (4.5, 9.0, 18.0)  # each of its three bottom supports, DESIGN.md: 9 mm
LATTICE_SCALES = (2 / 3, 1.0, 2.0)  # its lattice (nelx, nely) × these, D = 1 mm: the domain's size
DESIGN_SPAN_MM = 89.0  # the span of particle centres at the default 90 × 30 lattice
TOP_VARIANTS = {  # Fig. 4c: variant -> (scene overrides, solver)
    "base": ((), "newton"),
    "nofilter": ((("optimization.filter", False),), "newton"),
    "ramp": ((), "fire"),
}


@dataclass(frozen=True)
class PaperPlan:
    """How the paper's runs are sized: ``lattices`` case -> (nelx, nely), None = the case's own;
    ``max_steps``: OC step cap (None: the case's ``max_steps``)."""

    name: str
    lattices: dict
    max_steps: int | None
    note: str

    def capped(self, max_steps: int) -> "PaperPlan":
        """The same plan with every optimisation capped at ``max_steps`` OC steps."""
        return PaperPlan(f"{self.name}, at most {max_steps} OC steps", self.lattices, max_steps,
                         f"{self.note}; every optimisation capped at {max_steps} OC steps")

    def overrides(self, case: str) -> tuple:
        size = self.lattices.get(case)
        return () if size is None else (("nelx", size[0]), ("nely", size[1]))


PLANS = {
    "full": PaperPlan("full", {}, None, "the cases at their own size (DESIGN.md), OC runs to convergence or "
                                        "the case's max_steps (200; three_support_settlement 400)"),
    "quick": PaperPlan("quick", {TOP: (30, 10), SETTLEMENT: (30, 10), BEAM: (30, 11)}, 8,
                       "lattices of 30 × 10 (beam 30 × 11) and 8 OC steps: the machinery and the qualitative "
                       "comparisons, not the paper's numbers"),
}


def run_name(case: str, material: str, variant: str = "base") -> str:
    return f"{case}-{material}" + ("" if variant == "base" else f"-{variant}")


def evaluation_name(case: str, design_material: str, material: str) -> str:
    return f"{case}-{design_material}--as-{material}"


@dataclass(frozen=True)
class GeometryPoint:
    """One evaluation of the geometry the paper's text leaves open: ``parameter`` ("plate",
    "supports" or "lattice") at ``value`` (a width in mm, or the (nelx, nely) lattice), the
    design optimised for ``design`` (None: the uniform start χ = f) evaluated with ``material``."""

    parameter: str
    value: float | tuple
    design: str | None
    material: str

    @property
    def name(self) -> str:
        value = f"{self.value:g}mm" if self.parameter != "lattice" else "x".join(map(str, self.value))
        return f"{TOP}-{self.design or 'uniform'}--as-{self.material}-{self.parameter}={value}"


def plate_overrides(width_mm: float) -> tuple:
    """three_support_top's plate (the top-row particles pushed down and held in x) ``width_mm``
    wide at the default lattice, centred, as fractions of the span (so it scales with nelx)."""
    half = 0.5 * width_mm / DESIGN_SPAN_MM
    region = [0.5 - half, 0.5 + half]
    return (("support.4.region.x", region), ("imposed.1.region.x", region))


def support_overrides(width_mm: float) -> tuple:
    """Its three bottom supports each ``width_mm`` wide at the default lattice (the lateral ones
    from the domain's ends inwards, the centre one centred), as fractions of the span."""
    w = width_mm / DESIGN_SPAN_MM
    return (("support.1.region.x", [0.0, w]), ("support.2.region.x", [0.5 - 0.5 * w, 0.5 + 0.5 * w]),
            ("support.3.region.x", [1.0 - w, 1.0]))


def top_lattice(plan: PaperPlan) -> tuple[int, int]:
    """three_support_top's (nelx, nely) in ``plan``."""
    size = plan.lattices.get(TOP)
    if size is None:
        from ..scene import load_case

        lattice = load_case(TOP).lattice
        size = (lattice.nelx, lattice.nely)
    return tuple(size)


def lattice_sizes(plan: PaperPlan) -> list[tuple[int, int]]:
    """The (nelx, nely) of the lattice sweep: the plan's three_support_top lattice × LATTICE_SCALES."""
    nelx, nely = top_lattice(plan)
    return [(round(nelx * k), round(nely * k)) for k in LATTICE_SCALES]


def geometry_points(plan: PaperPlan) -> list[GeometryPoint]:
    """The plate and support widths (the uniform design and both base designs, each evaluated
    with lin and weak) and the domain's size (the uniform design: an optimised design belongs
    to its lattice)."""
    widths = [GeometryPoint(parameter, width, design, material)
              for parameter, values in (("plate", PLATE_WIDTHS_MM), ("supports", SUPPORT_WIDTHS_MM))
              for width in values for design in (None, *TOP_MATERIALS) for material in TOP_MATERIALS]
    sizes = [GeometryPoint("lattice", size, None, material) for size in lattice_sizes(plan)
             for material in TOP_MATERIALS]
    return widths + sizes


def geometry_tasks(plan: PaperPlan) -> list[Task]:
    """The evaluations of :func:`geometry_points`, each from rest on the quasi-static path."""
    size = plan.overrides(TOP)
    tasks = []
    for point in geometry_points(plan):
        if point.parameter == "lattice":
            overrides = (("nelx", point.value[0]), ("nely", point.value[1]))
        else:
            overrides = size + (plate_overrides if point.parameter == "plate" else support_overrides)(point.value)
        tasks.append(Task(name=point.name, kind="evaluate", case=TOP, material=point.material, overrides=overrides,
                          design=point.design and run_name(TOP, point.design)))
    return tasks


def paper_tasks(plan: PaperPlan) -> list[Task]:
    """The optimisations first, then the cross-evaluations, then the geometry sweeps."""
    runs, evaluations = [], []
    for case, materials, variants in ((TOP, TOP_MATERIALS, TOP_VARIANTS),
                                      (SETTLEMENT, GRID_MATERIALS, {"base": TOP_VARIANTS["base"]}),
                                      (BEAM, GRID_MATERIALS, {"base": TOP_VARIANTS["base"]})):
        size = plan.overrides(case)
        for material in materials:
            for variant, (overrides, solver) in variants.items():
                runs.append(Task(name=run_name(case, material, variant), kind="optimize", case=case,
                                 material=material, overrides=size + overrides, max_steps=plan.max_steps,
                                 solver=solver))
        for design in materials:
            for material in materials:
                evaluations.append(Task(name=evaluation_name(case, design, material), kind="evaluate", case=case,
                                        material=material, overrides=size, design=run_name(case, design)))
    return runs + evaluations + geometry_tasks(plan)
