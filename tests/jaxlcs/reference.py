"""Plain-python reference networks, from the paper's text (Sect. 4, eqs. 2-3) and SPEC 2.2-2.5.

One classifier, one neuron and one sub-step at a time, in python floats (float64), with no jax and
no vectorisation, so that it shares no code and no layout tricks with the kernels under test. A
network is given in the padded layout of `jaxlcs.population.Networks` for one classifier, as nested
lists or numpy arrays:

    weights[t][s], enabled[t][s]: t = H hidden then O outputs, s = I inputs then H hidden
    bias[t], alive[h], sign[h]

Illegal links (input->output, and hidden->hidden for the MLP) are never read, and a dead hidden
neuron is skipped entirely, whatever the arrays hold for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def _sigmoid(v: float) -> float:
    return 1.0 / (1.0 + math.exp(-v))


def mlp_forward(weights, enabled, bias, alive, x) -> list[float]:
    """Output activations of a feed-forward sigmoid MLP (SPEC 2.2)."""
    n_in = len(x)
    n_hidden = len(alive)
    n_out = len(weights) - n_hidden
    hidden = [0.0] * n_hidden
    for h in range(n_hidden):
        if not alive[h]:
            continue
        total = float(bias[h])
        for i in range(n_in):
            if enabled[h][i]:
                total += float(weights[h][i]) * float(x[i])
        hidden[h] = _sigmoid(total)
    out = []
    for o in range(n_out):
        t = n_hidden + o
        total = float(bias[t])
        for h in range(n_hidden):
            if alive[h] and enabled[t][n_in + h]:
                total += float(weights[t][n_in + h]) * hidden[h]
        out.append(_sigmoid(total))
    return out


@dataclass
class LIF:
    """The paper's LIF constants (Sect. 4, SPEC §0)."""

    a: float = 0.3
    b: float = 0.05
    c: float = 0.0
    mthresh: float = 1.0


@dataclass
class RolloutResult:
    counts: list[int]  # output spikes in the window
    membrane: list[float]  # inputs, hidden, outputs after the window
    hidden_spikes: list[bool]  # hidden spikes of the last sub-step
    margin: float  # smallest |m - mthresh| met at any spike test (how close a float could flip it)


def lif_neuron(m: float, current: float, p: LIF) -> tuple[bool, float, float]:
    """One neuron, one sub-step: eq. 2, clamped at 0 ("m is always > 0"), then eq. 3.

    Returns (spiked, new membrane, |m - mthresh| before the reset)."""
    m = m + (current + p.a - p.b * m)
    m = max(0.0, m)
    margin = abs(m - p.mthresh)
    if m > p.mthresh:
        return True, p.c, margin
    return False, m, margin


def snn_rollout(
    weights,
    enabled,
    alive,
    sign,
    x,
    membrane,
    hidden_spikes,
    p: LIF,
    window: int,
    input_current: bool = False,
) -> RolloutResult:
    """Present x for `window` sub-steps to one spiking network (SPEC 2.3-2.5).

    Each sub-step updates the inputs (current = input value), then each live hidden neuron
    (current = this sub-step's input spikes plus last sub-step's hidden spikes, each times the
    link weight and the sign of the sending neuron), then each output (current = this sub-step's
    hidden spikes). `membrane` lists inputs, hidden, outputs; `hidden_spikes` are the spikes of the
    sub-step before the first. With `input_current` (XCSFConfig.snn_input = "current") there are
    no input spikes: each input value times its link weight is current to the hidden neurons, and
    the input membranes are left as they are.
    """
    n_in = len(x)
    n_hidden = len(alive)
    n_out = len(weights) - n_hidden
    m_in = [float(v) for v in membrane[:n_in]]
    m_hid = [float(v) for v in membrane[n_in : n_in + n_hidden]]
    m_out = [float(v) for v in membrane[n_in + n_hidden :]]
    prev_hidden = [bool(alive[h]) and bool(hidden_spikes[h]) for h in range(n_hidden)]
    counts = [0] * n_out
    margin = math.inf

    for _ in range(window):
        drive = [float(v) for v in x]  # input_current: the values themselves
        if not input_current:
            for i in range(n_in):
                spiked, m_in[i], gap = lif_neuron(m_in[i], float(x[i]), p)
                drive[i] = 1.0 if spiked else 0.0
                margin = min(margin, gap)

        s_hid = [False] * n_hidden
        for h in range(n_hidden):
            if not alive[h]:
                continue
            current = 0.0
            for i in range(n_in):
                if enabled[h][i]:
                    current += float(weights[h][i]) * drive[i]
            for j in range(n_hidden):
                if alive[j] and enabled[h][n_in + j] and prev_hidden[j]:
                    current += float(sign[j]) * float(weights[h][n_in + j])
            s_hid[h], m_hid[h], gap = lif_neuron(m_hid[h], current, p)
            margin = min(margin, gap)

        for o in range(n_out):
            t = n_hidden + o
            current = 0.0
            for j in range(n_hidden):
                if alive[j] and enabled[t][n_in + j] and s_hid[j]:
                    current += float(sign[j]) * float(weights[t][n_in + j])
            spiked, m_out[o], gap = lif_neuron(m_out[o], current, p)
            counts[o] += int(spiked)
            margin = min(margin, gap)

        prev_hidden = s_hid

    return RolloutResult(counts, m_in + m_hid + m_out, prev_hidden, margin)
