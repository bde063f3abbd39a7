"""The peer for `cargo bench --bench model`: onnxruntime from Python on long inputs.

Runs a motionlake ONNX model on random motion images of FRAMES frames with THREADS intra-op
threads and prints the best frames/s over ROUNDS runs (after one warm-up run), nothing else.

    python ort_python_peer.py MODEL.onnx FRAMES THREADS ROUNDS
"""

import sys
import time

import numpy as np
import onnxruntime as ort


def main() -> None:
    path, frames, threads, rounds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.log_severity_level = 3  # the graph's norm_max input-with-default warning is expected
    session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    height = session.get_inputs()[0].shape[2]
    image = np.random.default_rng(0).integers(0, 256, (1, 3, height, frames)).astype(np.float32)
    feed = {"motion_image": image}
    session.run(None, feed)
    best = float("inf")
    for _ in range(rounds):
        start = time.perf_counter()
        session.run(None, feed)
        best = min(best, time.perf_counter() - start)
    print(f"{frames / best:.1f}")


if __name__ == "__main__":
    main()
