"""The files that ship with the package: default models, gains, designs and the report's studies.

The repository's ``models/``, ``design/`` and ``studies/`` folders are the only copies of these
files.  An installed wheel carries them as package data under ``iehec_ocp/data/`` with the same
layout (``pyproject.toml`` maps the three folders to ``iehec_ocp.data.*``), so that the relative
paths between them (a problem file's ``model = "../models/iehec_mass.toml"``, a study's
``ROOT / "design"``) hold in both places.  :func:`bundled_file` finds a file in the installed data,
else in the source tree the package was imported from (a checkout, an editable install), never
in the working directory.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DATA_FOLDERS", "DEFAULT_MODEL", "DEFAULT_CONVENTIONAL_MODEL", "DEFAULT_GAINS", "data_root",
           "bundled_file"]

#: The repository folders shipped as package data.
DATA_FOLDERS = ("models", "design", "studies")
#: The default model of ``simulate`` and of the comparison (IEHEC circuit, mass loads).
DEFAULT_MODEL = "models/iehec_mass.toml"
#: The valve-controlled circuit of the comparison.
DEFAULT_CONVENTIONAL_MODEL = "models/conventional_mass.toml"
#: The thesis's velocity-PI gains, the default of every closed loop.
DEFAULT_GAINS = "design/thesis_pi.toml"

_PACKAGE = Path(__file__).resolve().parents[1]


def data_root() -> Path:
    """The folder holding ``models/``, ``design/`` and ``studies/``.

    ``iehec_ocp/data`` of an installed package, else the source tree's root (the folder of the
    ``iehec_ocp`` package imported).

    Returns
    -------
    Path
        The data folder (absolute).
    """
    installed = _PACKAGE / "data"
    return installed if (installed / "models").is_dir() else _PACKAGE.parent


def bundled_file(relative: str) -> Path:
    """The bundled file ``relative`` (e.g. ``"design/thesis_pi.toml"``), as an absolute path.

    The path is returned whether or not the file exists: a reader then names it in its error.

    Parameters
    ----------
    relative : str
        Path relative to the data folder, e.g. ``"design/thesis_pi.toml"``.

    Returns
    -------
    Path
        The absolute path (which may not exist).

    Examples
    --------
    >>> bundled_file(DEFAULT_GAINS).name
    'thesis_pi.toml'
    """
    return data_root() / relative
