"""The registry of the paper's tables (A-F): which CHORD configurations each row trains, and the paper's figures.

A :class:`Row` is a set of dotted ``key=value`` overrides on a
:class:`chord.train.chord.ChordExperiment` (the same syntax as ``--set``, applied with
:func:`chord.config.resolve`) and the paper's figures for it. Row overrides change what a row
*is* (feature streams, prior method), never its training budget: ``gn.train.*`` and
``gs.train.*`` keys are refused, so every row of a table trains with the preset's epochs,
batch and schedule (:func:`row_overrides_ok`).

The paper's figures are copied from ``chord-iccv2023.tex``. Their keys are
``<metric>_<pose>``: ``cd_est`` / ``cd_gt`` (Chamfer distance in the paper's unit,
10 mm^2), ``pd_*`` (cm), ``pv_*`` (cm^3), under +Est.pose or +GT.pose. Where the source we
have lacks a table's numbers (Tables C and D live in ``tables/prior_pose.tex``, which is
``\\input`` but not in the paper folder) the rows carry none and the report says so.

A table that needs what chord does not have yet carries ``missing``: a one-line reason,
which ``chord bench`` prints before exiting with status 2 (:class:`TableUnavailable`).
Table F is implemented as one row (the default CHORD config) reported per category.
"""

from __future__ import annotations

from dataclasses import dataclass, field

PAPER_UNIT_MM2 = 10.0
"""The paper's tables give the Chamfer distance in units of 10 mm^2 (docs/conventions.md)."""

POSE_LABELS = {"gt": "+GT.pose", "est": "+Est.pose"}


class TableUnavailable(ValueError):
    """A table chord cannot run yet; ``str(error)`` is one line saying what it needs."""


@dataclass(frozen=True)
class Row:
    """One row of a table: a CHORD configuration and the paper's figures for it.

    Attributes:
        name: short unique name within the table (``--rows`` selects by it; files are named after it).
        overrides: ``key=value`` overrides on the preset's ``ChordExperiment`` (``--set`` syntax).
        paper: the paper's figures, ``{"cd_est": 7.69, "cd_gt": 3.11, ...}`` (CD in 10 mm^2).
        cells: the row's descriptive cells under :attr:`Table.columns` (e.g. which features are on).
    """

    name: str
    overrides: tuple[str, ...] = ()
    paper: dict[str, float] = field(default_factory=dict)
    cells: tuple[str, ...] = ()


@dataclass(frozen=True)
class Table:
    """One table of the paper.

    Attributes:
        name: the letter (``A`` .. ``F``). title: what it measures.
        rows: its rows, in the paper's order.
        pose: the pose setting of the paper's main column (``gt`` | ``est``).
        poses: the pose settings every row is evaluated under, the first the table's main one (``("gt",)``:
            ground-truth poses; ``"est"`` adds the shipped preceding network's, with MPJPE). The shipped network
            is far from the paper's accuracy (docs/models.md): under its poses every row sits near the prior at
            a wrong pose, so the comparisons run on ground-truth poses and Table A adds ``est``.
        paper_columns: the paper figures shown beside ours, ``(key, header)``, keys of :attr:`Row.paper`.
        columns: headers of the rows' descriptive :attr:`Row.cells`.
        per_category: report the (single) row per category (Table F) instead of one line per row.
        category_paper: the paper's figures per category (``{"bottle": {"cd_est": 19.86}}``) for ``per_category``.
        eval_overrides: ``key=value`` overrides of the evaluation (:class:`chord.bench.chord.ChordEvalConfig`)
            for every row of the table (Table E: ``object_maps=gt``).
        missing: empty when chord can run the table, else the one-line reason it cannot yet.
    """

    name: str
    title: str
    rows: tuple[Row, ...] = ()
    pose: str = "gt"
    poses: tuple[str, ...] = ("gt",)
    paper_columns: tuple[tuple[str, str], ...] = ()
    columns: tuple[str, ...] = ()
    per_category: bool = False
    category_paper: dict[str, dict[str, float]] = field(default_factory=dict)
    eval_overrides: tuple[str, ...] = ()
    missing: str = ""

    def select(self, names: list[str] | tuple[str, ...] | None) -> tuple[Row, ...]:
        """The rows named in ``names`` (in the table's order; None or empty: all).

        Raises:
            ValueError: a name that is not a row of this table (the message lists them).
        """
        if not names:
            return self.rows
        known = [r.name for r in self.rows]
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f"table {self.name} has no row {', '.join(unknown)} (its rows: {', '.join(known)})")
        return tuple(r for r in self.rows if r.name in names)

    def check_available(self) -> None:
        """Raises TableUnavailable: the table needs what chord does not have yet."""
        if self.missing:
            raise TableUnavailable(f"table {self.name} ({self.title}) cannot run yet: it needs {self.missing}")


def row_overrides_ok(row: Row) -> None:
    """Raises ValueError: a row override that changes the training budget (``gn.train.*``, ``gs.train.*``)."""
    for item in row.overrides:
        key = item.partition("=")[0].strip()
        if key.startswith(("gn.train.", "gs.train.")):
            raise ValueError(f"row {row.name}: override {item!r} changes the training budget; every row of a "
                             "table trains with the preset's")


def _awareness_row(name: str, appearance: bool, shape: bool, pose: bool, cd_est: float, cd_gt: float) -> Row:
    flag = {True: "true", False: "false"}
    mark = {True: "✓", False: "✗"}
    return Row(name, (f"gs.model.use_appearance={flag[appearance]}", f"gs.model.use_shape={flag[shape]}",
                      f"gs.model.use_pose={flag[pose]}"),
               {"cd_est": cd_est, "cd_gt": cd_gt}, ("✓", mark[appearance], mark[shape], mark[pose]))


# The paper's Table 2 (\label{tab:three_awarenesses}, "B. Ablation on Three Awareness"): Chamfer distance in
# units of 10 mm^2 under +Est.pose and +GT.pose, in the paper's row order; the image feature is always on.
TABLE_B = Table(
    "B", "gain of the three awarenesses of G_S (image features always on)",
    rows=(
        _awareness_row("I", False, False, False, 12.88, 8.16),
        _awareness_row("I+A", True, False, False, 8.25, 3.78),
        _awareness_row("I+S", False, True, False, 7.99, 3.45),
        _awareness_row("I+P", False, False, True, 8.14, 3.80),
        _awareness_row("I+A+S", True, True, False, 7.93, 3.38),
        _awareness_row("I+A+P", True, False, True, 7.96, 3.49),
        _awareness_row("I+S+P", False, True, True, 7.94, 3.29),
        _awareness_row("I+A+S+P", True, True, True, 7.69, 3.11),
    ),
    pose="gt",
    paper_columns=(("cd_est", "paper CD (10 mm², +Est.pose)"), ("cd_gt", "paper CD (10 mm², +GT.pose)")),
    columns=("image", "appearance", "shape", "pose"),
)

_SHAPE_ONLY = ("gs.model.use_appearance=false", "gs.model.use_shape=true", "gs.model.use_pose=false")
# The paper's "C. Different Object Shape Prior" (\label{table:prior_ablation}, +Est.pose): its numbers are in
# tables/prior_pose.tex, which the paper source we have does not include, so the rows carry none.
TABLE_C = Table(
    "C", "object shape priors: voxel mean, DeepSDF latent mean, DIT template (G_S with the shape feature only)",
    rows=tuple(Row(m, (f"data.prior_method={m}", *_SHAPE_ONLY), {}, (label,))
               for m, label in (("voxel", "voxel mean"), ("deepsdf", "DeepSDF latent mean"), ("dit", "DIT template"))),
    pose="est",
    paper_columns=(("cd_est", "paper CD (10 mm², +Est.pose)"),),
    columns=("prior",),
)

# The paper's Table 1 (\label{tab:cmp_sota}, "A. CHORD vs SOTAs"): CD (10 mm^2), PD (cm), PV (cm^3). Its
# supplementary (Sec. "CHORD -vs- AlignSDF_C and iHOI_C") defines AlignSDF_C as (x, x~, f_img(x)) -> SDF and
# iHOI_C as (x, x~, f_img(x), f_pose(x)) -> SDF, x~ the query in the prior's canonical frame: here the shared
# G_S with exactly those streams (chord.models.gs.VARIANTS). The paper retrained AlignSDF's and iHOI's own
# networks with those inputs, so its AlignSDF_C (3.89 under +GT.pose) is not its Table B image-only row (8.16);
# ours is the same network as Table B's "I" row (and shares its runs). Every row is evaluated under both
# settings: +GT.pose and +Est.pose (the shipped preceding network, with its MPJPE). The paper's MPJPE differs
# between rows because its hand-pose module shares G_S's backbone in training; ours is a separate network, so
# the three rows share one hand estimate and one MPJPE.
_POINTS_IMAGE = ("gs.model.use_appearance=false", "gs.model.use_shape=false")
TABLE_A = Table(
    "A", "CHORD against AlignSDF_C and iHOI_C (category-level: the prior's pose given)",
    rows=(Row("alignsdf_c", (*_POINTS_IMAGE, "gs.model.use_pose=false"),
              {"cd_est": 8.28, "cd_gt": 3.89, "pd_est": 0.54, "pd_gt": 0.48, "pv_est": 3.71, "pv_gt": 3.16,
               "mpjpe_est": 6.18},
              ("x, x~, image",)),
          Row("ihoi_c", (*_POINTS_IMAGE, "gs.model.use_pose=true"),
              {"cd_est": 8.14, "cd_gt": 3.80, "pd_est": 0.54, "pd_gt": 0.48, "pv_est": 3.61, "pv_gt": 3.03,
               "mpjpe_est": 6.20},
              ("x, x~, image, pose",)),
          Row("chord", ("gs.model.use_appearance=true", "gs.model.use_shape=true", "gs.model.use_pose=true"),
              {"cd_est": 7.69, "cd_gt": 3.11, "pd_est": 0.42, "pd_gt": 0.36, "pv_est": 2.79, "pv_gt": 2.30,
               "mpjpe_est": 6.08},
              ("x, x~, image, appearance, shape, pose",))),
    pose="gt",
    poses=("gt", "est"),
    paper_columns=(("cd_gt", "paper CD (10 mm², +GT.pose)"), ("pd_gt", "paper PD (cm, +GT.pose)"),
                   ("pv_gt", "paper PV (cm³, +GT.pose)"), ("cd_est", "paper CD (10 mm², +Est.pose)"),
                   ("pd_est", "paper PD (cm, +Est.pose)"), ("pv_est", "paper PV (cm³, +Est.pose)"),
                   ("mpjpe_est", "paper MPJPE (mm, +Est.pose)")),
    columns=("G_S inputs",),
)

# The paper's "D. Different Pose Feature" (\label{table:pose_ablation}, +Est.pose): numbers in the missing
# tables/prior_pose.tex, so the rows carry none. The full CHORD G_S with each pose feature
# (chord.hand.pose_features.POSE_FEATURES); HALO's occupancy is not available: a signed distance to the hand
# stands in for it.
TABLE_D = Table(
    "D", "pose features of G_S: ContactPose 23-d, hand SDF 1-d (for HALO), iHOI 45-d, CHORD 48-d",
    rows=tuple(Row(kind, (f"gs.model.pose_feature={kind}",), {}, (label,)) for kind, label in (
        ("contactpose23", "ContactPose: joint distances, nearest hand point (23)"),
        ("hand_sdf1", "signed distance to the hand (1, for HALO)"),
        ("ihoi45", "iHOI: 15 finger-joint frames (45)"),
        ("chord48", "CHORD: 16 joint frames (48)"))),
    pose="est",
    paper_columns=(("cd_est", "paper CD (10 mm², +Est.pose)"),),
    columns=("pose feature",),
)

# The paper's Table 5 (\label{table:normal_depth_ablation}, "E. Different Appearance Feature", +Est.pose, with
# ground-truth maps as G_S's inputs): CD in 10 mm^2. Every row trains and evaluates G_S on the true object maps
# (data.object_maps=gt, eval object_maps=gt); "joint" is the z-buffer of the true hand and object maps, what
# rendering them together gives (chord.models.features.joint_maps).
_GT_MAPS = ("data.object_maps=gt",)
TABLE_E = Table(
    "E", "appearance features of G_S: no maps, normals only, depths only, joint vs separate hand/object renders "
         "(true maps)",
    rows=(Row("none", (*_GT_MAPS, "gs.model.use_appearance=false"), {"cd_est": 7.88}, ("none",)),
          Row("normals", (*_GT_MAPS, "gs.model.appearance_maps=normals"), {"cd_est": 8.03}, ("normals",)),
          Row("depths", (*_GT_MAPS, "gs.model.appearance_maps=depths"), {"cd_est": 7.58}, ("depths",)),
          Row("joint", (*_GT_MAPS, "gs.model.appearance_maps=joint"), {"cd_est": 7.45}, ("normal + depth, joint",)),
          Row("separate", (*_GT_MAPS, "gs.model.appearance_maps=separate"), {"cd_est": 7.07},
              ("normals + depths, separate",))),
    pose="est",
    paper_columns=(("cd_est", "paper CD (10 mm², +Est.pose)"),),
    columns=("maps",),
    eval_overrides=("object_maps=gt",),
)

# The paper's Table 6 (\label{tab:all_cat}, "F. Generalization Ability"): CD (10 mm^2) per category under
# +Est.pose on COMIC (unseen objects), OakInk and DexYCB (unseen views); the paper lists no mug (its mug is Table
# A) and N/A where a dataset lacks the category. Its model trains on COMIC, OakInk and DexYCB together; ours on
# chord's data (``chord bench --table F --dataset oakink|dexycb --root PATH`` evaluates it on a local copy).
TABLE_F = Table(
    "F", "CHORD per category (the default CHORD config)",
    rows=(Row("chord", ()),),
    pose="est",
    paper_columns=(("cd_est", "paper CD (10 mm², +Est.pose, COMIC)"), ("cd_est_oakink", "paper CD (OakInk)"),
                   ("cd_est_dexycb", "paper CD (DexYCB)")),
    per_category=True,
    category_paper={"bottle": {"cd_est": 19.86, "cd_est_oakink": 34.37, "cd_est_dexycb": 10.24},
                    "knife": {"cd_est": 69.11, "cd_est_oakink": 32.63},
                    "camera": {"cd_est": 37.85, "cd_est_oakink": 74.97},
                    "trigger_sprayer": {"cd_est": 43.07, "cd_est_oakink": 38.81},
                    "box": {"cd_est": 15.50, "cd_est_dexycb": 19.16}},
)

TABLES: dict[str, Table] = {t.name: t for t in (TABLE_A, TABLE_B, TABLE_C, TABLE_D, TABLE_E, TABLE_F)}
"""Every table of the paper by its letter (``chord bench --table B``)."""


def get_table(name: str) -> Table:
    """The table named ``name`` (a letter, any case).

    Raises:
        ValueError: no such table.
    """
    table = TABLES.get(name.upper())
    if table is None:
        raise ValueError(f"no table {name!r}; the tables are {', '.join(TABLES)}")
    return table
