"""seg2d tests run on shared 2-core machines: keep torch to one intra-op thread per process."""
import torch

torch.set_num_threads(1)
