"""``sttrack import-waymo`` and ``sttrack export-waymo``: real Waymo Open Dataset files in and out."""

from __future__ import annotations

import warnings
from pathlib import Path

import click


@click.command("import-waymo", context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--wod-v2", "wod_v2", type=click.Path(path_type=Path), default=None,
              metavar="DIR", help="WOD v2 folder: labels from DIR/lidar_box/*.parquet, ego poses "
              "(which define the frames) from DIR/vehicle_pose/*.parquet.")
@click.option("--detections", type=click.Path(path_type=Path), default=None, metavar="FILE.bin",
              help="Waymo v1 Objects binary (a prediction file) to import as detections; "
              "context_name is the segment.")
@click.option("--identity-poses", is_flag=True, default=False,
              help="Without --wod-v2: assume a stationary ego (identity poses at the detections' "
              "timestamps). Wrong for a moving ego.")
@click.option("--out", type=click.Path(path_type=Path), required=True, metavar="DIR",
              help="Dataset folder to create (absent or empty).")
def import_waymo(wod_v2: Path | None, detections: Path | None, identity_poses: bool,
                 out: Path) -> None:
    """Import WOD v2 labels and poses and/or v1 detections into a dataset folder.

    Every detection must lie on a frame of the segment's vehicle_pose. Without --wod-v2 the
    command refuses detections unless --identity-poses is given.
    """
    from sttrack.data.waymo import convert

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", convert.IdentityPosesWarning)
        summary = convert.import_waymo(out, wod_v2=wod_v2, detections=detections,
                                       identity_poses=identity_poses)
    for w in caught:
        click.echo(f"sttrack: warning: {w.message}", err=True)
    parts = [f"{summary.segments} segments", f"{summary.frames} frames"]
    parts.append(f"{summary.labels} labels" if summary.has_labels else "no labels")
    parts.append(f"{summary.detections} detections" if detections is not None
                 else "no detections (empty detections/ tables)")
    click.echo(f"wrote {out}: " + ", ".join(parts))


@click.command("export-waymo", context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--tracks", type=click.Path(path_type=Path), required=True, metavar="TRACKS",
              help="Tracks folder (<segment>.parquet files).")
@click.option("--out", type=click.Path(path_type=Path), required=True, metavar="FILE.bin",
              help="Waymo v1 Objects binary to write (replaced atomically if it exists).")
def export_waymo(tracks: Path, out: Path) -> None:
    """Export a tracks folder as one Waymo v1 Objects binary for Waymo's evaluation tools.

    object.id is our track id, Label.metadata holds speed and acceleration (null values are
    left unset), context_name the segment and frame_timestamp_micros the frame.
    """
    from sttrack.data.waymo import convert

    count = convert.export_waymo(tracks, out)
    click.echo(f"wrote {out}: {count} objects")
