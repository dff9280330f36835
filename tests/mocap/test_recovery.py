"""Recovery from dropped frames (issue 15 item 2): re-acquisition in the 2-D tracker and the
closed loop through frames the integration node skips, against the studio's ground truth.
(The filter's innovation cap and reset: test_filter.py; predictions by frame number at the
cameras: test_mocap_nodes.py.)"""

from __future__ import annotations

import numpy as np
import pytest

from mocap.offline import make_studio, studio_pipeline


@pytest.fixture(scope="module")
def wave() -> object:
    return make_studio(6, "wave", 0, 30)


@pytest.mark.parametrize("camera", [0, 4])
def test_a_hand_lost_to_a_wrong_prediction_is_reacquired_within_three_frames(
        wave: object, camera: int) -> None:
    studio = wave
    pipe = studio_pipeline(studio)  # type: ignore[arg-type]
    tracker = pipe.trackers[camera]

    def run(reacquire_after: int) -> list[float]:
        tracker.reset()
        tracker.reacquire_after = reacquire_after
        errors = []
        for f in range(14):
            truth = studio.ground_truth(f)  # type: ignore[attr-defined]
            pred = truth.uv[camera].copy()
            if f >= 8:
                # From frame 8 on the integration node's prediction of the left hand is
                # 90 px off (above the hand, on no skin): e.g. frames dropped upstream.
                pred[2] += (0.0, -90.0)
            obs = tracker.update(studio.render(camera, f).yuyv, pred,  # type: ignore[attr-defined]
                                 np.ones(6, dtype=bool))
            err = float(np.linalg.norm(obs.positions[2] - truth.uv[camera][2]))
            errors.append(err if np.isfinite(err) else np.inf)
        return errors

    errors = run(1)
    assert max(errors[:8]) < 6.0  # tracked while the prediction was right
    assert errors[8] == np.inf  # lost at frame 8, where the prediction sent the search
    # Back from the silhouette's skin within 3 frames, and held since (the wrong prediction
    # is doubted for a few frames: the tracker's own track wins); hand within 6 px (the
    # tracker's hands are 1-3 px off the truth here).
    first = next(i for i in range(9, 14) if errors[i] < 6.0)
    assert first <= 8 + 3, errors
    assert all(e < 6.0 for e in errors[first:]), errors
    # Trusting the prediction (the old behaviour) never finds it again.
    assert all(e == np.inf for e in run(0)[8:])


def test_the_closed_loop_recovers_from_twenty_percent_dropped_frames() -> None:
    """Frames skipped at the integration node (seeded, 20 %): the cameras still track them
    with the prediction aged to their frame, the next integrated frame is predicted by frame
    number. Measured with this seed: per-point median 2-17 mm, p95 <= 43 mm, smoothed
    points at most 49 mm from the truth (the same as without drops)."""
    frames = 45
    studio = make_studio(6, "walk", 0, frames)
    pipe = studio_pipeline(studio)
    rng = np.random.default_rng(1)
    errors, smoothed_max, skipped = [], 0.0, 0
    for f in range(frames):
        images = [studio.render(c, f).yuyv for c in range(6)]
        if f > 5 and rng.random() < 0.2:
            pipe.skip(f, images)
            skipped += 1
            continue
        r = pipe.step(f, f / studio.fps, images)
        truth = studio.ground_truth(f).points
        e = np.linalg.norm(r.points - truth, axis=1)
        errors.append(np.where(r.method >= 2, e, np.nan))  # reconstructed this frame
        smoothed_max = max(smoothed_max, float(np.nanmax(np.linalg.norm(r.smoothed - truth,
                                                                        axis=1))))
    assert skipped >= 6  # the drops happened (7 with this seed)
    med = np.nanmedian(np.array(errors), axis=0) * 1e3
    # The live target with 10 % drops is a median <= 20 mm; 25 mm here for 20 %.
    assert (med <= 25.0).all(), med
    # No smoothed point ever far off (issue: <= 0.3 m; live it once jumped to 4.2 m).
    assert smoothed_max <= 0.15, smoothed_max


def test_the_integration_nodes_drop_injection_is_seeded_and_counted_apart() -> None:
    import threading

    from mocap.nodes._integrate import INJECTED_DROP, integrate_pre, integrate_user
    from rpv_async.node import AsyncInputs, Inputs, Outputs

    studio = {"cameras": 2, "motion": "wave", "seed": 0, "frames": 30, "_frames": 30}

    def dropped(seed: int) -> list[int]:
        state = integrate_pre({**studio, "drop_share": 0.3, "drop_seed": seed})
        out = []
        for frame in range(30):
            outputs = Outputs(frame, {}, lambda name, value: None, threading.Event())
            blobs = (np.zeros((6, 6), np.float32), np.zeros((6, 6), np.float32))
            integrate_user(Inputs(frame, {"blobs": blobs}, {}, False), outputs,
                           AsyncInputs({}), state)
            if outputs.skipped:
                assert outputs.skip_reason == INJECTED_DROP == "injected_drop"
                out.append(frame)
        # A dropped frame is not integrated: the integrator saw the others only.
        assert len(state.results) == 30 - len(out)
        return out

    first = dropped(0)
    assert 3 <= len(first) <= 16  # 30 % of 30, binomial (9 expected)
    assert dropped(0) == first  # seeded: the same frames again
    assert dropped(1) != first
    with pytest.raises(ValueError, match="drop_share"):
        integrate_pre({**studio, "drop_share": 1.5})


def test_the_fitted_body_never_turns_faster_than_max_pan_rate() -> None:
    """Hands and feet swapped in one frame's points (a labelling slip the filter let
    through) make the estimated pan flip by half a turn; the fit turns by max_pan_rate / fps
    at most instead (here the swapped labels stick: the fusion orients the next frames'
    labels by the swapped prediction, so the figure then turns round at that rate)."""
    import math

    from mocap.body import BodyModel
    from mocap.geometry import CameraGroup
    from mocap.offline import make_studio
    from mocap.pipeline import Integrator

    studio = make_studio(6, "wave", 0, 12)
    group = CameraGroup(list(studio.cameras))

    class SwapAt:
        """A filter double: the estimate is the measurement, hands and feet swapped at
        frame 5 (the sixth call)."""

        def __init__(self) -> None:
            self.calls = 0

        def step(self, measured: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            out = measured.copy()
            if self.calls == 5:
                out[[2, 3, 4, 5]] = out[[3, 2, 5, 4]]
            self.calls += 1
            return out, out.copy()

    def pans(max_pan_rate: float | None) -> tuple[list[float], int]:
        integ = Integrator(list(studio.cameras), fps=30.0, model=BodyModel.from_height(1.7),
                           filter=SwapAt(), max_pan_rate=max_pan_rate, foot_model=False)
        out = []
        for f in range(8):
            r = integ.integrate(f, f / 30.0, group.project(studio.ground_truth(f).points))
            out.append(float(r.pose.pan))
        return out, integ.pan_capped

    free, _ = pans(None)
    capped, count = pans(3.0)
    jump = abs(math.remainder(free[5] - free[4], 2 * math.pi))
    assert jump > 2.0  # uncapped: the figure flips round (about pi)
    steps = [abs(math.remainder(b - a, 2 * math.pi)) for a, b in zip(capped, capped[1:],
                                                                     strict=False)]
    assert max(steps) <= 3.0 / 30.0 + 1e-9 and count >= 1
    assert capped[:5] == free[:5]  # the cap changes nothing while the points are right


def test_the_foot_model_uses_the_prediction_the_cameras_had_one_frame_late() -> None:
    """The cluster's steady state, by hand: the integration node runs one frame behind the
    cameras (lag 1), so a camera tracks frame f with the ``views`` made after frame f - 2.
    The foot model must compare the cameras' feet with that prediction (aged to f), not the
    newest: compared with the newest the feet were ~100 mm off (measured 102 / 105 mm
    median on this turn), with it 18 / 14 mm (offline, no lag: 12.5 / 11.7 mm)."""
    import threading

    from mocap.nodes._camera import capture_pre, capture_user
    from mocap.nodes._integrate import integrate_pre, integrate_user
    from rpv_async.channel import FrameMeta
    from rpv_async.config import OutputSpec
    from rpv_async.node import AsyncInputs, AsyncValue, Inputs, Outputs, TaskContext

    frames = 40
    studio = {"cameras": 6, "motion": "turn", "seed": 0, "frames": frames, "_frames": frames}
    cams = [capture_pre({**studio, "_pc": pc}) for pc in range(1, 7)]

    # What integrate_pre reads of its node: its async outputs and its lag.
    context = TaskContext(pc=7, keyword="mocap.integrate", frame_rate=30.0, frames=frames,
                          lag=1, outputs={"views": OutputSpec(shape=(1,), is_async=True)})
    integ = integrate_pre({**studio, "_frame_rate": 30.0, "_context": context})
    sent: dict[str, object] = {}
    history: list[object] = []
    for frame in range(frames):
        # The views the cameras have at frame f: those sent after integrating f - 2.
        views = AsyncValue(history[-2], 0.0, 7) if len(history) >= 2 else None
        blobs = []
        for cam in cams:
            arrays = {"blobs": np.zeros((6, 6), np.float32),
                      "image": np.zeros((240, 320, 2), np.uint8)}
            capture_user({}, Outputs(frame, arrays, lambda n, v: None, threading.Event()),
                         AsyncInputs({"views": views}), cam)
            blobs.append(arrays["blobs"])
        out = Outputs(frame, {}, sent.__setitem__, threading.Event())
        integrate_user(Inputs(frame, {"blobs": tuple(blobs)}, {"blobs": FrameMeta(frame, 0.0)},
                              False), out, AsyncInputs({}), integ)
        history.append(sent["views"])
    truth = integ.source.ground_truth
    err = np.array([np.linalg.norm(r.points - truth(r.frame), axis=1)
                    for r in integ.results]) * 1e3
    feet = np.nanmedian(err[:, 4:6], axis=0)
    assert (feet <= 30.0).all(), feet  # the live feet: 39-81 mm median
