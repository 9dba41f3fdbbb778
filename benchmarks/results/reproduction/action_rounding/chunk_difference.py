"""Chunks of the committed image_only policy on 40 deterministic observations, saved to argv[1]."""
import sys
import numpy as np
import torch
from evla_sim.policies.evla.processor_evla import load_evla_checkpoint, observation_to_model_input
torch.set_num_threads(1)
policy, pre, post = load_evla_checkpoint("policies/checkpoints/image_only")
rng = np.random.default_rng(0)
# a smooth synthetic frame family (gradients + blobs), far from pure noise
yy, xx = np.mgrid[0:260, 0:346]
out = []
for k in range(40):
    img = np.zeros((260, 346, 3), np.uint8)
    for c in range(3):
        img[..., c] = (60 + 40 * np.sin(xx / (20 + 3 * k + c)) + 30 * np.cos(yy / (15 + 2 * k))).clip(0, 255)
    state = rng.normal(0, 20, 6).astype(np.float32)
    batch = pre(observation_to_model_input({"image": img, "state": state}, policy.config))
    with torch.no_grad():
        chunk = post(policy.predict_action_chunk(batch))
    out.append(chunk.numpy())
np.save(sys.argv[1], np.concatenate(out))
print(torch.backends.cpu.get_cpu_capability())
