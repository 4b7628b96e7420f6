"""The PyTorch policy the interop tests export: one step of a batch-first LSTM with a linear
head, its state in and out, as docs/python-policies.md asks a lab to write it."""

import io

import onnx
import torch


class Policy(torch.nn.Module):
    """forward(x [1, 1, n_in], h0, c0 [layers, 1, hidden]) -> (y [1, 1, n_out], h, c)."""

    def __init__(self, n_in, hidden, n_out, layers):
        super().__init__()
        self.lstm = torch.nn.LSTM(n_in, hidden, layers, batch_first=True)
        self.head = torch.nn.Linear(hidden, n_out)

    def forward(self, x, h0, c0):
        y, (h, c) = self.lstm(x, (h0, c0))
        return self.head(y), h, c


def seeded(n_in, hidden, n_out, layers, seed):
    """A Policy with PyTorch's own initialisation from `seed`, in eval mode."""
    torch.manual_seed(seed)
    return Policy(n_in, hidden, n_out, layers).eval()


def export(policy, names=("obs", "h0", "c0", "action", "hn", "cn"), dynamic=False):
    """What `torch.onnx.export` (TorchScript exporter, opset 17) writes for `policy`, with the
    value names a PyTorch user would give; `dynamic` marks the batch axis dynamic."""
    lstm = policy.lstm
    state = torch.zeros(lstm.num_layers, 1, lstm.hidden_size)
    buf = io.BytesIO()
    axes = {names[0]: {0: "batch"}, names[3]: {0: "batch"}} if dynamic else None
    torch.onnx.export(policy, (torch.zeros(1, 1, lstm.input_size), state, state), buf,
                      input_names=list(names[:3]), output_names=list(names[3:]), opset_version=17,
                      dynamic_axes=axes, dynamo=False)
    return onnx.load_from_string(buf.getvalue())


@torch.no_grad()
def step_torch(policy, xs):
    """`policy` stepped one input at a time from a zero state, as the runtime steps it:
    the outputs [steps, n_out]."""
    lstm = policy.lstm
    h = c = torch.zeros(lstm.num_layers, 1, lstm.hidden_size)
    ys = []
    for x in xs:
        y, h, c = policy(torch.as_tensor(x, dtype=torch.float32).reshape(1, 1, -1), h, c)
        ys.append(y.reshape(-1).numpy())
    return ys
