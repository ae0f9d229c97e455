"""Record one test episode as a video at the emulator's full resolution (the paper's agent videos, Sec. 4.1).

The episode is test episode 0 of `deepga eval` (the same seed, the same
weights, the same evaluator and episode runner), so its score is episode 0's score.  One video
frame per agent step: the slots' `render(slot)` after the step, for Atari
ALE's 210x160 RGB screen of the step's last emulated frame, played at 60 Hz /
frame skip = 15 frames per second, real time.  Right after a reset the
emulator's screen is stale (a snapshot restore does not bring it back), so the
video starts with the first step.

Frames stream to the file as they come (a 400,000-frame episode is 100,000
video frames): GIF through Pillow, one exact local palette per frame (an
Atari screen has at most 128 colours); MP4 (H.264) through imageio-ffmpeg's
bundled ffmpeg (both in the "video" extra).  The video is written to a temporary file beside the target
and renamed over it at the end, so a failure leaves nothing half-written.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deepga_cli.engine.evaluate import TEST_MAX_FRAMES, Net, eval_seeds
from deepga_cli.engine.evaluator import InlineEvaluator, WorkerSetup
from deepga_cli.engine.worker import Episode, one_torch_thread
from deepga_cli.envs import EnvSpec
from deepga_cli.errors import ConfigError, DeepgaError, DependencyMissingError
from deepga_cli.genome.atomic import fsync_dir

VIDEO_SUFFIXES = (".gif", ".mp4")
ATARI_HZ = 60  # the Atari 2600's (NTSC) frame rate: one emulator frame is 1/60 s


class RecordError(DeepgaError):
    """A video that cannot be recorded: the env has no render, or the target cannot be written."""


@dataclass(frozen=True)
class Recording:
    """What `record_episode` wrote."""

    path: Path
    score: float  # the episode's return
    frames: int  # its game frames, reset no-ops included
    video_frames: int  # one per agent step
    fps: float


def _ffmpeg():
    """The imageio_ffmpeg module, or a DependencyMissingError naming the extra."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise DependencyMissingError(
            'writing .mp4 needs imageio-ffmpeg, which is not installed; install it with `pip install "deepga[video]"`,'
            " or record a .gif instead"
        ) from None
    return imageio_ffmpeg


def _pillow():
    """Pillow's GIF plugin, or a DependencyMissingError naming the extra."""
    try:
        from PIL import GifImagePlugin
    except ImportError:
        raise DependencyMissingError(
            'writing .gif needs Pillow, which is not installed; install it with `pip install "deepga[video]"`'
        ) from None
    return GifImagePlugin


def unknown_suffix(path: Path) -> str:
    """Why `path` names no video format, and the fix."""
    what = f"suffix {path.suffix!r}" if path.suffix else "no suffix"
    return f"{what} is not a video format deepga writes; name the file {' or '.join(VIDEO_SUFFIXES)}"


def check_target(path) -> Path:
    """Raise unless a video can be written at `path`: a known suffix, its writer installed, a writable folder.

    Raises:
        ConfigError: the suffix is neither .gif nor .mp4.
        DependencyMissingError: .mp4 without imageio-ffmpeg, .gif without Pillow.
        RecordError: `path` is a folder, or its folder is missing or not writable.
    """
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ConfigError(f"--record {path}: {unknown_suffix(path)}")
    if path.suffix.lower() == ".mp4":
        _ffmpeg()
    else:
        _pillow()
    folder = path.parent
    if path.is_dir():
        raise RecordError(f"--record {path}: is a folder; name a file in it, e.g. {path / ('episode' + path.suffix)}")
    if folder.exists() and not folder.is_dir():
        raise RecordError(f"--record {path}: {folder} is a file, not a folder; choose another path")
    if not folder.is_dir():
        raise RecordError(f"--record {path}: folder {folder} does not exist; create it or choose another path")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".probe")
    except OSError as e:
        raise RecordError(f"--record {path}: cannot write in {folder} ({e.strerror}); choose a folder you can write to") from None
    os.close(fd)
    os.unlink(probe)
    return path


def frames_per_second(spec: EnvSpec, slots) -> float:
    """Real-time video rate: the slots' Gymnasium-style ``metadata["render_fps"]``, else Atari's 60 Hz / frame skip."""
    fps = slots.metadata.get("render_fps")
    if fps:
        return float(fps)
    profile = getattr(slots, "profile", None)  # Atari "deepga-v1" slots; the paper-2018 ones do not render
    if spec.family == "atari" and getattr(profile, "frame_skip", 0):
        return ATARI_HZ / profile.frame_skip
    raise RecordError(f"env {spec.id!r} does not say its frame rate (no metadata['render_fps']); it cannot be recorded")


def _palettized(rgb: np.ndarray):
    """An RGB frame as a Pillow "P" image: exact colours when it has at most 256, else median cut."""
    from PIL import Image

    code = (rgb[..., 0].astype(np.uint32) << 16) | (rgb[..., 1].astype(np.uint32) << 8) | rgb[..., 2]
    colours, index = np.unique(code, return_inverse=True)
    if len(colours) > 256:
        return Image.fromarray(rgb, "RGB").quantize(256)
    im = Image.fromarray(index.reshape(code.shape).astype(np.uint8), "P")
    im.putpalette(np.stack([colours >> 16, colours >> 8, colours], axis=1).astype(np.uint8).tobytes())
    return im


class _GifWriter:
    """Streams frames into a looping GIF with Pillow's frame encoder: one frame in memory at a time."""

    def __init__(self, path: Path, fps: float):
        self.f = open(path, "wb")
        self.fps, self.count = fps, 0

    def append(self, rgb: np.ndarray) -> None:
        gif = _pillow()
        im = _palettized(rgb)
        # GIF delays are in 1/100 s: frame i lasts round((i+1)*100/fps) - round(i*100/fps), so 15 fps
        # alternates 7, 6, 7 and stays on time instead of drifting to 14.3 fps.
        cs = round((self.count + 1) * 100 / self.fps) - round(self.count * 100 / self.fps)
        if self.count == 0:
            header, _ = gif.getheader(im, None, {"loop": 0, "duration": cs * 10})
            self.f.write(b"".join(header))
        self.f.write(b"".join(gif.getdata(im, (0, 0), duration=cs * 10, include_color_table=True)))
        self.count += 1

    def close(self) -> None:
        if not self.count:
            raise RecordError(f"no frames to write to {self.f.name}")
        self.f.write(b";")  # the GIF trailer
        self.f.flush()
        os.fsync(self.f.fileno())
        self.f.close()

    def abort(self) -> None:
        self.f.close()


class _Mp4Writer:
    """Streams frames to ffmpeg (H.264, yuv420p: plays everywhere) through imageio-ffmpeg."""

    def __init__(self, path: Path, fps: float):
        self.path, self.fps, self.count, self.gen = path, fps, 0, None

    def append(self, rgb: np.ndarray) -> None:
        if self.gen is None:
            h, w = rgb.shape[:2]
            # macro_block_size 2: H.264 in yuv420p needs even sides; 210x160 is, so nothing is rescaled
            self.gen = _ffmpeg().write_frames(str(self.path), (w, h), fps=self.fps, codec="libx264",
                                              pix_fmt_out="yuv420p", macro_block_size=2, ffmpeg_log_level="error")
            self.gen.send(None)
        self.gen.send(np.ascontiguousarray(rgb, dtype=np.uint8))
        self.count += 1

    def close(self) -> None:
        if self.gen is None:
            raise RecordError(f"no frames to write to {self.path}")
        self.gen.close()
        with open(self.path, "rb") as f:
            os.fsync(f.fileno())

    def abort(self) -> None:
        if self.gen is not None:
            self.gen.close()


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def _video(path: Path, fps: float):
    """A writer whose file replaces `path` only if everything went well."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)  # ffmpeg reads the suffix
    os.close(fd)
    tmp, writer = Path(tmp), None
    try:
        writer = (_Mp4Writer if path.suffix.lower() == ".mp4" else _GifWriter)(tmp, fps)
        yield writer
        writer.close()
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it 0600; a video is for sharing, like any new file
        os.replace(tmp, path)
    except BaseException:
        if writer is not None:
            writer.abort()
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def record_episode(net: Net, spec: EnvSpec, path, seed: int = 0, max_frames: int = TEST_MAX_FRAMES,
                   device: str = "cpu", episodes: int = 1) -> Recording:
    """Play test episode 0 of `deepga eval --seed seed --episodes episodes` with `net` and write it as a video.

    Args:
        net: the weights (`evaluate.decode_net` or `evaluate.load_net`).
        spec: the environment (`evaluate.env_for`).
        path: the video, .gif or .mp4; replaced atomically.
        seed: the evaluation's seed: the episode is seeded as its episode 0.
        max_frames: the episode cap in game frames.
        episodes: the evaluation's episodes: one, or several (which take the other dense kernel,
            `Episode.several`), so the video is that evaluation's episode 0 exactly.

    Returns:
        The episode's score and frames (those of the evaluation's episode 0) and the video's length.

    Example:
        >>> rec = record_episode(load_net("net.h5"), resolve_env("Frostbite"), "frostbite.gif")
    """
    path = check_target(path)
    setup = WorkerSetup(spec, net.arch, None, None, 1, max_frames, device, net.obs_norm, weights=net.theta)
    writer = None
    with one_torch_thread():
        evaluator = InlineEvaluator(setup, on_step=lambda slots: writer.append(render(0)))  # the one episode runner
        try:
            slots = evaluator.runner.slots
            render = slots.render
            if not slots.renders:
                raise RecordError(f"env {spec.id!r} (profile {spec.profile!r}) cannot be recorded: its slots"
                                  f" ({type(slots).__name__}) have no render(slot); evaluate without --record")
            fps = frames_per_second(spec, slots)
            with _video(path, fps) as writer:
                episode = Episode(0, setup.weights, eval_seeds(seed, 1)[0], episodes > 1)
                ((_, score, frames, _),) = evaluator.play([episode], [])
            return Recording(path, score, frames, writer.count, fps)
        finally:
            evaluator.close()
