"""MJCF text of a design (hexapod.xml) and its viewing scene (scene.xml), written atomically.

hexapod.xml is the spec the bench simulates (mjcf.builder), saved as written and tidied
(mjcf.style): it compiles to the same model to round-off, so a calibrated design exported
here is the machine the bench rehearsed.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from calib.errors import InputError
from calib.files.atomic import (
    TEMPORARY_NAME_EXTRA,
    check_folder_creatable,
    check_name_length,
    check_output_path,
)
from calib.mechanism.design import Design
from mjcf.builder import build_spec, servo_gains
from mjcf.names import DRIVE_CLASS, PLATFORM_BODY
from mjcf.options import ModelOptions
from mjcf.scene import MODEL_FILE, scene_text
from mjcf.sizes import design_size
from mjcf.style import tidy

SCENE_FILE = "scene.xml"

__all__ = [
    "MODEL_FILE",
    "SCENE_FILE",
    "check_output_folder",
    "export",
    "export_texts",
    "model_xml",
    "scene_xml",
    "write_texts",
]


def _comments(design: Design, options: ModelOptions) -> dict[str, str]:
    """Where the numbers come from, keyed by the element they precede (mjcf.style.tidy)."""
    kp, kv = servo_gains(design, options)
    s = design.leg_scales
    stroke = "no stroke: ctrl unlimited" if design.stroke is None else "ctrlrange = the stroke"
    return {
        "": (
            "A Gough-Stewart hexapod made by `python -m mjcf export` (mjcf.builder) from a "
            "design: base joints b_i, platform joints a_i, leg offsets L0_i, leg scales s_i "
            "and the stroke. Numbers carry the fewest digits that read back within 1e-15 "
            "of their scale, so this file is the bench's model to round-off."
        ),
        "option": (
            f"timestep {options.timestep:g} s, Newton tolerance and iterations, gravity "
            f"{'on (MuJoCo default -9.81 m/s^2 along z)' if options.gravity else 'off'}: "
            "mjcf.options.ModelOptions (the loops' and servos' rates are per step); contacts "
            "off: the links of a calibration bench never touch."
        ),
        f"default/default/default[@class='{DRIVE_CLASS}']": (
            f"Slides and their position servos. armature {options.drive_armature:g} kg: "
            "rotor inertia times the squared screw ratio, J (2 pi / lead)^2. "
            f"kp {kp:.4g} N/m, kv {kv:.4g} N s/m: discrete critical damping of the heaviest "
            "leg-space mode of the reflected mass under implicitfast (mjcf.servo), "
            f"{options.servo_bandwidth:g} damping per step. {stroke}."
        ),
        "worldbody/body": (
            "Leg i: a cylinder at b_i, its z axis along the leg at home, carries the U joint "
            "(hinges u1, u2); the rod slides along z and its top site, L0_i from b_i, meets "
            f"platform joint a_i. Links {options.link_mass:g} kg each, slender-rod inertia."
        ),
        f"worldbody/body[@name='{PLATFORM_BODY}']": (
            "The platform at home, the forward kinematics of mid-stroke; its plate carries "
            f"the {options.platform_mass:g} kg platform mass; sites at the platform joints a_i."
        ),
        "equality": (
            "Site-form connects close the six loops (rod top to platform joint a_i). solref "
            f"has a {options.solref_timeconst:g}-step time constant (refsafe allows no less "
            f"than 2) and damping ratio {options.solref_dampratio:g}, which makes the gap "
            f"correction dead-beat; solimp {options.impedance:g} keeps that fraction of the "
            "constraint force stiff, so the gap is round-off without load and (1 - solimp) "
            "a (solref[0] / 2)^2 under an acceleration a (mjcf.options.max_timestep)."
        ),
        "actuator": (
            "Position servos on the slides. A leg with scale s (L = L0 + s q) has gear 1/s, "
            "so the actuator length is the commanded q while the slide travels s q, and "
            "gains kp s^2, kv s^2, so the servo acts on the slide as with s = 1"
            + (" (all s_i = 1 here)." if np.all(s == 1.0) else ".")
        ),
        "sensor": (
            "legi_encoder: actuator length = drive displacement q_i [m] (slide travel / s_i). "
            "tracker_pos/quat: the target site, in the tracker site's frame when there is one "
            "(else the platform pose in the base frame). legi_gap: rod top in the frame of "
            "platform joint a_i, the loop-closure gap. platform_pos/quat: the platform pose. "
            "pointk_pos: reflector k of a point tracker, if any."
        ),
        "keyframe": (
            "home: slides at s_i q_i and the platform at the home pose, which closes every "
            "loop; ctrl = q_i, mid-stroke."
        ),
    }


def model_xml(design: Design, options: ModelOptions | None = None) -> str:
    """The MJCF text of the hexapod model of `design`, with comments on the tuned values."""
    opts = ModelOptions() if options is None else options
    spec = build_spec(design, opts)
    # As written: exact numbers, fromto and <position> kept (MuJoCo manual, savecompiled).
    spec.compiler.savecompiled = False
    spec.compiler.savecanonical = False
    return tidy(spec.to_xml(), design_size(design), _comments(design, opts))


def scene_xml(design: Design) -> str:
    """A scene (floor, light, sky, camera) that includes hexapod.xml, scaled to the design."""
    return scene_text(design)


def check_output_folder(out_dir: str | os.PathLike[str], option: str = "--out") -> Path:
    """The output folder, checked before any work, or a one-line InputError naming `option`.

    Refused: an empty name, an existing file or a path under one, a missing folder that
    cannot be created (tried by creating and removing a folder in its nearest existing
    parent: permission bits say nothing of /proc or of root), and hexapod.xml or
    scene.xml inside it that cannot be replaced (calib.files.atomic.check_output_path: a
    folder, a device, an unwritable file or folder). Nothing is left behind.
    """
    text = os.fspath(out_dir)
    if not text.strip():
        raise InputError(f"{option}: empty path; give a folder for {MODEL_FILE} and {SCENE_FILE}")
    check_name_length(Path(text) / MODEL_FILE, option, TEMPORARY_NAME_EXTRA)
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise InputError(f"{option} {text}: is a file, not a folder")
    if out.is_dir():
        for name in (MODEL_FILE, SCENE_FILE):
            path = out / name
            if path.is_dir():
                raise InputError(
                    f"{option} {text}: {path} is a folder; remove it or give another folder"
                )
            check_output_path(path, option)
        return out
    check_folder_creatable(out, f"{option} {text}")
    return out


def export_texts(design: Design, options: ModelOptions | None = None) -> dict[str, str]:
    """The two files' texts by name (the design checked by building it); writes nothing."""
    return {MODEL_FILE: model_xml(design, options), SCENE_FILE: scene_xml(design)}


def write_texts(out_dir: str | Path, texts: dict[str, str], option: str = "out_dir") -> list[Path]:
    """Write texts (name -> text) into `out_dir` (created if missing), all or none.

    The paths are checked first (check_output_folder); every file is complete in a
    temporary file before the first is renamed into place, and should a rename still
    fail, the files already renamed are put back as they were (a file that did not exist
    is removed) and the folders made here are removed. Errors name `option`.
    """
    out = check_output_folder(out_dir, option)
    missing = [folder for folder in (out, *out.parents) if not folder.exists()]
    paths = [out / name for name in texts]
    try:
        out.mkdir(parents=True, exist_ok=True)  # the output folder is named by the user
        # Through a symbolic link to its target (as calib.files.atomic): replacing the link
        # would leave the target stale.
        finals = [p.resolve() if p.is_symlink() else p for p in paths]
        with contextlib.ExitStack() as stack:
            temporaries = []
            for path, text in zip(finals, texts.values(), strict=True):
                tmp = stack.enter_context(_temporary(path))
                tmp.write_text(text, encoding="utf-8")
                temporaries.append(tmp)
            _replace_all(finals, temporaries)
    except (OSError, InputError) as exc:
        for folder in missing:  # innermost first; only the empty folders made here
            with contextlib.suppress(OSError):
                folder.rmdir()
        if isinstance(exc, InputError):
            raise
        raise InputError(f"{option} {out}: cannot write ({exc.strerror or exc})") from None
    return paths


@contextlib.contextmanager
def _temporary(path: Path) -> Iterator[Path]:
    """A new empty temporary file beside `path`, removed on exit unless renamed away."""
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
    finally:
        tmp.unlink(missing_ok=True)


def _replace_all(paths: list[Path], temporaries: list[Path]) -> None:
    """Rename each temporary onto its path; on a failure undo the renames already made.

    Each existing file is first kept under a hard link beside it (removed at the end), so
    that undoing puts the old contents back.
    """
    backups: dict[Path, Path | None] = {}
    done: list[Path] = []
    try:
        for path, tmp in zip(paths, temporaries, strict=True):
            backup = None
            if path.is_file():
                backup = path.with_name(f".{path.name}.{os.getpid()}.bak")
                backup.unlink(missing_ok=True)
                try:
                    os.link(path, backup)
                except OSError:  # a file system without hard links
                    shutil.copy2(path, backup)
            backups[path] = backup
            os.chmod(tmp, 0o666 & ~_umask())
            os.replace(tmp, path)
            done.append(path)
    except BaseException:
        for path in done:
            old = backups[path]
            with contextlib.suppress(OSError):
                if old is None:
                    path.unlink()
                else:
                    os.replace(old, path)
        raise
    finally:
        for backup in backups.values():
            if backup is not None:
                backup.unlink(missing_ok=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def export(out_dir: str | Path, design: Design, options: ModelOptions | None = None) -> list[Path]:
    """Write hexapod.xml and scene.xml into `out_dir` (created if missing); return their paths.

    The paths are checked and both texts built (the design checked) before anything is
    written, and the files are written both or neither (write_texts), so a bad path or
    design or a failed write leaves neither file (and no new folder).
    """
    check_output_folder(out_dir, "out_dir")
    return write_texts(out_dir, export_texts(design, options))
