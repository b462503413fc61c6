"""The rerun timeline, read back with rerun's own reader: its entities, its layout (the
blueprint), the colours per method, the flag episodes and the video under the detections."""

from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import SHARED_DATA
from rerun.chunk import RrdReader

from fgposer import viz
from fgposer.flags import Flag
from fgposer.recording import Recording, load_recording, save_recording

PACKAGE = Path(__file__).resolve().parents[1] / "fgposer"
POSE2SIM_VIDEO = (SHARED_DATA / "pose2sim" / "S00_Demo_Session" / "S00_P00_SingleParticipant"
                  / "S00_P00_T01_BalancingTrial" / "videos" / "cam01.mp4")


def read(path: Path):
    """Rows per temporal entity, the timelines, the static entities, and every column of each
    entity as Python lists (static and temporal together)."""
    rows, timelines, static = defaultdict(int), set(), set()
    columns: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    reader = RrdReader(path)
    for chunk in reader.stream(store=reader.recordings()[0]):
        entity = chunk.entity_path
        if chunk.is_static:
            static.add(entity)
        else:
            rows[entity] += chunk.num_rows
            timelines |= set(chunk.timeline_names)
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            columns[entity][name] += batch.column(name).to_pylist()
    return rows, timelines, static, columns


def read_blueprint(path: Path) -> dict[str, dict]:
    """The blueprint's views by name: class, origin, and the components of their properties
    (``EyeControls3D:tracking_entity``, ``PlotLegend:visible``, ...)."""
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    entities: dict[str, dict] = defaultdict(dict)
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                value = batch.column(name).to_pylist()[-1]
                if isinstance(value, list) and len(value) == 1:
                    value = value[0]
                entities[chunk.entity_path][name] = value
    views = {}
    for entity, values in entities.items():
        if entity.count("/") == 2 and "ViewBlueprint:display_name" in values:
            props = {k: v for e, vals in entities.items() if e.startswith(entity + "/")
                     for k, v in vals.items()}
            views[values["ViewBlueprint:display_name"]] = {
                "class": values["ViewBlueprint:class_identifier"],
                "origin": "/" + values["ViewBlueprint:space_origin"].lstrip("/"), **props}
    return views


def _rgb(packed) -> tuple[int, int, int]:
    """rerun's packed 0xRRGGBBAA colour as (r, g, b)."""
    packed = packed[0] if isinstance(packed, list) else packed
    return ((packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255)


def test_timeline_has_the_promised_entities_and_frames(estimates, tmp_path):
    rec, (full, fixed) = estimates
    path = viz.write_timeline(tmp_path / "timeline.rrd", rec, [full, fixed])
    rows, timelines, static, _ = read(path)
    F = len(fixed.t_s)
    assert {"frame", "time"} <= timelines
    assert {"/world", "/world/floor", "/world/cam0", "/legend"} <= static
    for method in ("full", "fixed-lag"):
        for part in ("skeleton", "joints", "pelvis", "imus", "contacts", "ankle_targets",
                     "ankle_rays"):
            assert rows[f"/world/{method}/{part}"] == F, part
        for part in ("detections", "model", "model_bones", "outliers"):
            assert rows[f"/world/cam0/{method}/{part}"] == F
        assert rows[f"/plots/error_cm/{method}"] == F
        assert rows[f"/plots/solve_ms/{method}"] == F
        # log10: a frame whose term costs nothing has no point
        assert F - 2 <= rows[f"/plots/cost/{method}/orientation"] <= F
        for series in ("left", "right", "lower_foot"):
            assert rows[f"/plots/contact/{method}/{series}"] == F
    assert rows["/world/fixed-lag/smoothed"] == rows["/plots/error_cm/fixed-lag-smoothed"] == F
    assert "/world/full/smoothed" not in rows
    assert rows["/world/truth/skeleton"] == F


def test_the_layout_follows_the_pelvis_and_gives_one_quantity_per_plot(estimates, tmp_path):
    rec, (full, fixed) = estimates
    path = viz.write_timeline(tmp_path / "timeline.rrd", rec, [full, fixed])
    views = read_blueprint(path)
    (view3d,) = [v for v in views.values() if v["class"] == "3D"]
    assert view3d["EyeControls3D:tracking_entity"].lstrip("/") == "world/fixed-lag/pelvis"
    eye = np.array(view3d["EyeControls3D:position"])
    look = np.array(view3d["EyeControls3D:look_target"])
    assert np.linalg.norm(look - fixed.T_online[0, :3, 3]) < 1e-6  # framed on the subject
    assert np.linalg.norm(eye - look) == pytest.approx(viz.EYE_DISTANCE_M, rel=1e-6)
    by_origin = {v["origin"]: (name, v) for name, v in views.items()}
    assert by_origin["/world/cam0"][1]["class"] == "2D"
    assert by_origin["/legend"][1]["class"] == "2D"
    assert by_origin["/log"][1]["class"] == "TextLog"
    name, error = by_origin["/plots/error_cm"]
    assert "cm" in name and error["PlotLegend:visible"] is False  # the legend view says it
    assert "ms" in by_origin["/plots/solve_ms"][0]
    for method in ("full", "fixed-lag"):
        assert "log10" in by_origin[f"/plots/cost/{method}"][0]
        assert by_origin[f"/plots/contact/{method}"][1]["class"] == "TimeSeries"
    # the camera view is framed on the detections when there is no video under them
    x_range = by_origin["/world/cam0"][1]["VisualBounds2D:range"]
    assert x_range is not None


def test_each_method_has_one_colour_everywhere(estimates, tmp_path):
    rec, (full, fixed) = estimates
    path = viz.write_timeline(tmp_path / "timeline.rrd", rec, [full, fixed])
    _, _, _, columns = read(path)
    colours = {}
    for method in ("full", "fixed-lag"):
        seen = {
            "3D bones": _rgb(columns[f"/world/{method}/skeleton"]["LineStrips3D:colors"][0]),
            "3D joints": _rgb(columns[f"/world/{method}/joints"]["Points3D:colors"][0]),
            "2D model": _rgb(columns[f"/world/cam0/{method}/model"]["Points2D:colors"][0]),
            "error plot": _rgb(columns[f"/plots/error_cm/{method}"]["SeriesLines:colors"][0]),
            "solve plot": _rgb(columns[f"/plots/solve_ms/{method}"]["SeriesLines:colors"][0]),
        }
        assert set(seen.values()) == {viz.COLORS[method]}, seen
        colours[method] = viz.COLORS[method]
    assert colours["full"] != colours["fixed-lag"]
    truth = columns["/world/truth/skeleton"]
    assert _rgb(truth["LineStrips3D:colors"][0]) == viz.COLORS["truth"]
    assert max(truth["LineStrips3D:radii"][0]) < min(
        columns["/world/fixed-lag/skeleton"]["LineStrips3D:radii"][0])  # thin
    legend = columns["/legend"]
    labels = legend["Points2D:labels"][0]
    legend_colours = dict(zip(labels, map(_rgb, legend["Points2D:colors"][0]), strict=True))
    assert legend_colours["full"] == viz.COLORS["full"]
    assert legend_colours["fixed-lag"] == viz.COLORS["fixed-lag"]
    assert "truth" in legend_colours and "fixed-lag smoothed" in legend_colours


def test_flags_are_one_row_per_episode_and_a_lane_each(estimates, tmp_path):
    rec, (full, fixed) = estimates
    flags = np.zeros(len(fixed.t_s), dtype=np.int64)
    flags[91:141] |= Flag.NO_KEYPOINTS
    flags[100:105] |= Flag.SENSOR_MISSING
    flags[200:203] |= Flag.NO_KEYPOINTS
    flags[250] |= Flag.RESTARTED
    flagged = replace(fixed, flags=flags)
    assert viz.flag_episodes(flags) == [(91, 140, "no_keypoints"), (100, 104, "sensor_missing"),
                                        (200, 202, "no_keypoints"), (250, 250, "restarted")]
    path = viz.write_timeline(tmp_path / "timeline.rrd", rec, [flagged])
    rows, _, _, columns = read(path)
    texts = columns["/log/fixed-lag"]["TextLog:text"]
    assert len(texts) == 4
    assert texts[0][0].startswith("fixed-lag: frames 91-140 (") and texts[0][0].endswith(
        "50 frames): no_keypoints")
    assert texts[3][0].startswith("fixed-lag: frame 250 (") and texts[3][0].endswith(
        "restarted")
    assert rows["/plots/flags/fixed-lag/no_keypoints"] == 50 + 3
    assert rows["/plots/flags/fixed-lag/sensor_missing"] == 5


def test_only_viz_imports_rerun():
    importers = [p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py")
                 if "import rerun" in p.read_text() or "from rerun" in p.read_text()]
    assert importers == ["viz.py"]


def test_diagnostics_have_one_row_per_frame(estimates):
    _, (full, fixed) = estimates
    for est in (full, fixed):
        F = len(est.t_s)
        assert est.diagnostics["contact_confidence"].shape == (F, 2)
        assert est.diagnostics["biweight/cam0"].shape == (F, 17)
        assert np.isin(est.diagnostics["lower_foot"], (0.0, 1.0)).all()


# ------------------------------------------------------------------ the video


def _with_video(rec: Recording, video: Path, offset_s: float = 0.0) -> Recording:
    track = replace(rec.keypoints["cam0"], video=str(video), video_offset_s=offset_s)
    return replace(rec, keypoints={"cam0": track})


def test_the_recording_keeps_the_video_and_its_offset(estimates, tmp_path):
    rec, _ = estimates
    video = tmp_path / "take.mp4"
    video.write_bytes(b"")
    save_recording(_with_video(rec, video, 0.25), tmp_path / "rec")
    again = load_recording(tmp_path / "rec").keypoints["cam0"]
    assert Path(again.video) == video.absolute() and again.video_offset_s == 0.25
    assert load_recording(save_recording(rec, tmp_path / "plain")).keypoints["cam0"].video \
        is None


def test_video_frames_are_matched_to_the_frame_times():
    from fgposer.recording import KeypointTrack

    track = KeypointTrack("coco17", tuple(viz.LAYOUTS["coco17"].names), np.array([0.0]),
                          np.zeros((1, 17, 2)), np.ones((1, 17)), "v.mp4", 0.5)
    frame_ns = (np.arange(30) * 1e9 / 30).astype(np.int64)  # 1 s of a 30 fps video
    t_s = np.array([0.4, 0.5, 0.5 + 1 / 30, 1.0 + 1 / 60, 2.0])
    ns = viz._video_times_ns(track, t_s, frame_ns)
    assert ns[0] == -1  # before the video starts
    assert ns[1] == 0 and ns[2] == frame_ns[1]
    assert ns[3] == frame_ns[15] or ns[3] == frame_ns[16]
    assert ns[4] == -1  # after it ends


@pytest.mark.skipif(not POSE2SIM_VIDEO.is_file(),
                    reason=f"the Pose2Sim demo video is not at {POSE2SIM_VIDEO}")
def test_an_mp4_goes_in_as_a_video_asset_with_a_frame_reference_per_frame(estimates,
                                                                          tmp_path):
    rec, (full, fixed) = estimates
    path = viz.write_timeline(tmp_path / "timeline.rrd", _with_video(rec, POSE2SIM_VIDEO),
                              [fixed])
    rows, _, static, columns = read(path)
    assert "/world/cam0/video" in static
    assert columns["/world/cam0/video"]["AssetVideo:media_type"][0] == ["video/mp4"]
    # the video is 100 frames at 60 fps (1.67 s): every frame of the estimate in it has its
    # frame, at its own time
    in_video = fixed.t_s <= 99 / 60.0 + 0.5 / 60
    stamps = np.array(columns["/world/cam0/video"]["VideoFrameReference:timestamp"],
                      dtype=float).ravel()
    assert rows["/world/cam0/video"] == len(stamps) == int(in_video.sum())
    assert np.abs(stamps / 1e9 - fixed.t_s[in_video]).max() <= 0.5 / 60 + 1e-6
    views = read_blueprint(path)
    cam = next(v for v in views.values() if v["origin"] == "/world/cam0")
    assert cam["VisualBounds2D:range"] is not None  # the whole image
    assert path.stat().st_size < 20e6  # the video is referred to, not copied frame by frame


def test_a_container_rerun_cannot_read_goes_in_as_reduced_jpeg_frames(estimates, tmp_path):
    rec, (full, fixed) = estimates
    cam = rec.cameras["cam0"]
    video = tmp_path / "take.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 60.0,
                             (cam.width_px, cam.height_px))
    for k in range(30):
        writer.write(np.full((cam.height_px, cam.width_px, 3), 4 * k, np.uint8))
    writer.release()
    path = viz.write_timeline(tmp_path / "timeline.rrd", _with_video(rec, video), [fixed],
                              stride=3)
    rows, _, static, columns = read(path)
    assert "/world/cam0/video" not in static
    assert rows["/world/cam0/image"] == 10  # frames 0, 3, ..., 27 of the 30 in the video
    assert columns["/world/cam0/image"]["EncodedImage:media_type"][0] == ["image/jpeg"]


def test_a_missing_video_is_a_warning_not_a_failure(estimates, tmp_path):
    rec, (full, fixed) = estimates
    with pytest.warns(RuntimeWarning, match="is not there"):
        path = viz.write_timeline(tmp_path / "timeline.rrd",
                                  _with_video(rec, tmp_path / "gone.mp4"), [fixed])
    rows, _, static, _ = read(path)
    assert "/world/cam0/video" not in static and rows["/world/cam0/fixed-lag/detections"]


def test_the_root_uncertainty_is_an_ellipsoid_and_a_plot(estimates, tmp_path):
    rec, (full, fixed) = estimates
    F = len(fixed.t_s)
    sigmas = np.array([0.01, 0.02, 0.05])  # m, along a turned frame
    c, s = np.cos(0.3), np.sin(0.3)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    cov = np.tile(R @ np.diag(sigmas ** 2) @ R.T, (F, 1, 1))
    cov[5] = np.nan  # a frame without a covariance: no ellipsoid, no point
    path = viz.write_timeline(tmp_path / "timeline.rrd", rec,
                              [replace(fixed, root_cov=cov, uncertainty_ms=np.ones(F))])
    rows, _, _, columns = read(path)
    assert rows["/world/fixed-lag/root_uncertainty"] == rows["/plots/root_sigma_cm/fixed-lag"] \
        == F - 1
    half = np.array(columns["/world/fixed-lag/root_uncertainty"]["Ellipsoids3D:half_sizes"][0])
    np.testing.assert_allclose(np.sort(half.ravel()), 2 * sigmas, rtol=1e-5)  # 2 sigma
    centre = np.array(columns["/world/fixed-lag/root_uncertainty"]["Ellipsoids3D:centers"][0])
    np.testing.assert_allclose(centre.ravel(), fixed.T_smoothed[0, :3, 3], atol=1e-5)
    sigma_cm = np.array(columns["/plots/root_sigma_cm/fixed-lag"]["Scalars:scalars"],
                        dtype=float).ravel()
    np.testing.assert_allclose(sigma_cm, 100 * sigmas.max(), rtol=1e-6)
    views = read_blueprint(path)
    assert any(v["origin"] == "/plots/root_sigma_cm" for v in views.values())


def _write_video(path: Path, width: int, height: int, frames: int, fps: float = 60.0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (width, height))
    for k in range(frames):
        writer.write(np.full((height, width, 3), 4 * k % 256, np.uint8))
    writer.release()


def test_import_records_the_video_beside_the_json(estimates, tmp_path):
    """Pose2Sim's layout: <trial>/pose/<cam>_json/ from <trial>/videos/<cam>.avi."""
    from fgposer.io.importer import Source, read_keypoint_source
    from fgposer.io.openpose import write_openpose_json

    rec, _ = estimates
    cam = rec.cameras["cam0"]
    (tmp_path / "videos").mkdir()
    video = tmp_path / "videos" / "cam01.avi"
    _write_video(video, 64, 48, 10)
    track = rec.keypoints["cam0"]
    short = replace(track, t_s=track.t_s[:10], uv_px=track.uv_px[:10], conf=track.conf[:10])
    write_openpose_json(short, tmp_path / "pose" / "cam01_json", "cam01", fps=60.0)
    got = read_keypoint_source(Source("openpose", tmp_path / "pose" / "cam01_json", "cam0"),
                               {"cam0": cam}, tmp_path / "calib.toml", None, None)
    assert Path(got.track.video) == video.resolve() and got.track.video_offset_s == 0.0


def test_detect_records_its_video(tmp_path):
    from fgposer.body import LAYOUTS
    from fgposer.detect import detect_video

    class Still:
        layout = LAYOUTS["coco17"]

        def detect(self, frame):
            return np.full((17, 2), 10.0), np.full(17, 0.9)

    video = tmp_path / "take.avi"
    _write_video(video, 64, 48, 5)
    track = detect_video(video, Still())
    assert Path(track.video) == video.resolve() and len(track.t_s) == 5
