"""The output folder: the one place that names every file rasterfield writes or reads there.

``build`` writes :func:`build_files`; ``mesh`` reuses a build only when :func:`reuse_files` are
all there and match the build's manifest, and writes :data:`MESH_FILES`; ``compare`` writes
:data:`COMPARE_FILES`. Paths are relative to the output folder, with ``/`` separators.
"""

from __future__ import annotations

BUILD_JSON = "build.json"
SIZE_TIF = "size.tif"
SIZE_POS = "size.pos"
SIZE_STRUCTURED = "size.structured"
SIZE_PNG = "size.png"
FIELDS_DIR = "fields"
WINDOWS_DIR = "windows"
CRITERIA_DIR = "criteria"
MESH_MSH = "mesh.msh"
MESH_JSON = "mesh.json"
MESH_PNG = "mesh.png"
EXPORT_FILES = {"ugrid": "mesh.nc", "fort14": "fort.14", "2dm": "mesh.2dm"}
"""Model formats of ``rasterfield mesh --export`` and their files."""
MESH_FILES = (MESH_MSH, MESH_JSON, MESH_PNG, *EXPORT_FILES.values())
COMPARE_JSON = "compare.json"
COMPARE_PNG = "compare.png"
COMPARE_FILES = (COMPARE_JSON, COMPARE_PNG)

OUTPUTS = (SIZE_TIF, SIZE_POS, SIZE_STRUCTURED, SIZE_PNG, CRITERIA_DIR, FIELDS_DIR)
"""What a build can be asked to write (``--outputs``); build.json always. The nested windows'
GeoTIFFs come with size.tif."""
DEFAULT_OUTPUTS = (SIZE_TIF, SIZE_POS, SIZE_STRUCTURED, SIZE_PNG, CRITERIA_DIR)
"""What a build writes unless told: every output but ``fields/`` (each field's size is its
criterion through the field's ramp, both in build.json and criteria/: written on request)."""


def outputs_of(outputs=None, plot: bool = True) -> frozenset:
    """The outputs a build writes: ``outputs`` (names of :data:`OUTPUTS`; None:
    :data:`DEFAULT_OUTPUTS`), without size.png unless ``plot``. ValueError naming an unknown
    one."""
    chosen = frozenset(DEFAULT_OUTPUTS if outputs is None else outputs)
    unknown = sorted(chosen - set(OUTPUTS))
    if unknown:
        raise ValueError(f"outputs {unknown}: not build outputs; choose from {list(OUTPUTS)}")
    return chosen - ({SIZE_PNG} if not plot else set())


def field_tif(name: str) -> str:
    """A field's ramped size."""
    return f"{FIELDS_DIR}/{name}.tif"


def criterion_tif(name: str) -> str:
    """A field's criterion f (true lengths)."""
    return f"{CRITERIA_DIR}/{name}.tif"


def window_tif(level: int, index: int) -> str:
    """A nested refinement window's size grid (``index``: its position in build.json's
    ``nesting.windows``)."""
    return f"{WINDOWS_DIR}/level{level}_{index}.tif"


def window_structured(level: int, index: int) -> str:
    """A nested refinement window's size grid as a gmsh Structured-field file (with
    ``size.structured``: the fast path, :func:`rasterfield.gmsh_driver.mesh_sea`)."""
    return f"{WINDOWS_DIR}/level{level}_{index}.structured"


def window_criterion_tif(level: int, index: int, name: str) -> str:
    """A width field's criterion in a nested refinement window."""
    return f"{WINDOWS_DIR}/level{level}_{index}/{name}.tif"


def build_files(config, outputs=frozenset(DEFAULT_OUTPUTS)) -> list[str]:
    """Every file a build of ``config`` writing ``outputs`` (:func:`outputs_of`) writes, but for
    the nested windows' (:func:`window_tif`), whose number only the build knows."""
    files = [f for f in (SIZE_TIF, SIZE_POS, SIZE_STRUCTURED, SIZE_PNG) if f in outputs]
    for folder, name in ((FIELDS_DIR, field_tif), (CRITERIA_DIR, criterion_tif)):
        if folder in outputs:
            files += [name(fc.name) for fc in config.fields]
    return files + [BUILD_JSON]


def reuse_files(config) -> list[str]:
    """What ``mesh`` needs from a build to reuse it."""
    return [SIZE_TIF, SIZE_POS, SIZE_STRUCTURED] + [criterion_tif(fc.name)
                                                    for fc in config.fields]


def is_build_output(relpath: str) -> bool:
    """Whether a file in an output folder is one a build writes (of any config): what a new
    build replaces. Mesh and compare files depend on the build, so a new build replaces them
    too."""
    top = relpath.split("/", 1)[0]
    return (relpath in (SIZE_TIF, SIZE_POS, SIZE_STRUCTURED, SIZE_PNG, BUILD_JSON)
            or top in (FIELDS_DIR, CRITERIA_DIR, WINDOWS_DIR) or is_mesh_output(relpath)
            or relpath in COMPARE_FILES)


def is_mesh_output(relpath: str) -> bool:
    """Whether a file is one ``mesh`` writes (what a new mesh replaces)."""
    return relpath in MESH_FILES
