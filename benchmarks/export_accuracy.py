"""How close exported networks come to deepga's own forward, and to exact arithmetic, on the 4M Atari net.

Plays 100 Frostbite frames with a genome of `atari-large` (the golden 3-mutation genome and two
mutations of sigma 0.05 on it), then compares on those frames and on 100 random frames:
deepga's batched float32 forward, the `.pt` module (`PolicyNet`), onnxruntime on the `.onnx`
export, and a float64 forward of the same weights. Prints max absolute differences, the outputs'
scale, and whether the actions agree: the numbers behind tests/test_netexport.py's tolerance.

    python benchmarks/export_accuracy.py

Needs onnx and onnxruntime (`pip install 'deepga[onnx]'`); builds the 2^23-value prefix table in the cache.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from deepga_cli.engine import netexport  # noqa: E402
from deepga_cli.engine.evaluate import decode_net  # noqa: E402
from deepga_cli.genome import dga  # noqa: E402
from deepga_cli.genome.noise import NoiseSpec, NoiseTable  # noqa: E402
from deepga_cli.policies.torch_net import BatchedPolicy, module_from_flat  # noqa: E402

GENOME = Path(__file__).resolve().parents[1] / "formats" / "vectors" / "genome-atari-large-3mut.dga"


def main() -> None:
    import onnxruntime

    warnings.simplefilter("ignore")
    table = NoiseTable.open(NoiseSpec(length=1 << 23))
    gf = dga.read_genome(GENOME)
    gf = dataclasses.replace(gf, genome=gf.genome.child(1_234_567, 0.05).child(2_345_678, 0.05))
    net = decode_net(gf, table)
    policy, w = BatchedPolicy(gf.arch), torch.as_tensor(net.theta)[None]
    module = netexport.policy_net(gf.arch, net.theta)
    exact = module_from_flat(gf.arch, net.theta).double()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "net.onnx"
        t0 = time.perf_counter()
        netexport.save_onnx(path, module)
        print(f"ONNX export: {time.perf_counter() - t0:.2f} s, {path.stat().st_size:,} bytes")
        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        rng = np.random.default_rng(1)
        for name, x in (("recorded Frostbite", netexport.recorded_observations(gf, net.theta)),
                        ("random", rng.integers(0, 256, (100, 84, 84, 4), dtype=np.uint8))):
            ref = policy.forward(w, torch.as_tensor(x)[None])[0].double().numpy()
            with torch.no_grad():
                f64 = exact(torch.as_tensor(x).double() / 255).numpy()
                pt = module(torch.as_tensor(x)).double().numpy()
            onnx_out, onnx_act = session.run(["outputs", "action"], {"obs": x})
            onnx_out = onnx_out.astype(np.float64)
            print(f"{name} frames: max |output| {np.abs(f64).max():.2f}")
            for label, out in (("deepga float32", ref), (".pt module", pt), ("onnxruntime", onnx_out)):
                print(f"  {label:<15} vs float64 {np.abs(out - f64).max():.3g}   vs deepga {np.abs(out - ref).max():.3g}")
            print(f"  actions equal deepga's: onnx {np.array_equal(onnx_act, ref.argmax(-1))},"
                  f" .pt {np.array_equal(pt.argmax(-1), ref.argmax(-1))} ({len(set(onnx_act.tolist()))} distinct)")


if __name__ == "__main__":
    main()
