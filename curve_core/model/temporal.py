"""Stage 8: the LSTM-attention temporal module and the aleatoric prediction head (App. B.5)."""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence


def prefix_lengths(frame_mask: Tensor) -> Tensor:
    """Number of valid frames per sequence; frames must be left-aligned (a prefix mask).

    Shapes: ``(B, T)`` boolean -> ``(B,)`` int64. Raises ``ValueError`` otherwise.
    """
    lengths = frame_mask.sum(dim=-1)
    steps = torch.arange(frame_mask.shape[-1], device=frame_mask.device)
    if not torch.equal(frame_mask, steps < lengths.unsqueeze(-1)):
        raise ValueError("frame_mask must mark a prefix of each sequence (left-aligned frames)")
    if bool((lengths < 1).any()):
        raise ValueError("every sequence needs at least one frame")
    return lengths


class TemporalAttention(nn.Module):
    """RS2G's ``lstm_attn``: projection, LSTM, and attention of every step on the last state.

    .. math::
        o_{1..T}, h_T = \\mathrm{LSTM}(W g_{1..T}), \\quad
        a_t = \\mathrm{softmax}_t(o_t^\\top h_T), \\quad c = \\sum_t a_t o_t

    where :math:`g_t` is frame :math:`t`'s graph embedding; padded steps get no attention and
    sequences are packed, so a padded sequence gives its unpadded result.

    Args:
        in_channels (int): graph embedding size.
        proj_channels (int): projection size before the LSTM (RS2G: 50).
        hidden (int): LSTM hidden size (RS2G: 20).

    Shapes:
        - input: ``g (B, T, in_channels)``, ``frame_mask (B, T)`` boolean prefix mask
        - output: ``(B, hidden)``
    """

    def __init__(self, in_channels: int, proj_channels: int, hidden: int) -> None:
        super().__init__()
        self.in_channels, self.proj_channels, self.hidden = in_channels, proj_channels, hidden
        self.proj = nn.Linear(in_channels, proj_channels)
        self.lstm = nn.LSTM(proj_channels, hidden, batch_first=True)

    def forward(self, g: Tensor, frame_mask: Tensor) -> Tensor:
        projected = torch.relu(self.proj(g))  # (B, T, P)
        if bool(frame_mask.all()):
            # Full windows (a served session's usual case) need no packing: same result.
            steps, (h_n, _) = self.lstm(projected)  # (B, T, H)
        else:
            lengths = prefix_lengths(frame_mask)
            packed = pack_padded_sequence(
                projected, lengths.cpu(), batch_first=True, enforce_sorted=False
            )
            out, (h_n, _) = self.lstm(packed)
            steps, _ = pad_packed_sequence(out, batch_first=True, total_length=g.shape[1])
        last = h_n[-1]  # (B, H)
        logits = (steps @ last.unsqueeze(-1)).squeeze(-1)  # (B, T)
        attention = torch.softmax(logits.masked_fill(~frame_mask, float("-inf")), dim=-1)
        return (attention.unsqueeze(-1) * steps).sum(dim=1)  # (B, H)

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}({self.in_channels} -> {self.proj_channels}, "
            f"lstm_hidden={self.hidden})"
        )


class AleatoricHead(nn.Module):
    """MLP head with class-logit means and log-variances (paper App. C, L_pred).

    .. math::
        [\\mathrm{logits}_\\mu, \\mathrm{logits}_{\\log\\sigma^2}] = f_{pred}(c)

    Args:
        in_channels (int): size of the temporal summary.
        hidden (int): hidden width.
        num_classes (int, optional): output classes (default: 2).
        dropout (float, optional): dropout on the hidden layer (default: 0.5).

    Shapes:
        - input: ``(B, in_channels)``
        - output: ``logits_mu (B, num_classes)``, ``logits_logvar (B, num_classes)``
    """

    def __init__(
        self, in_channels: int, hidden: int, num_classes: int = 2, dropout: float = 0.5
    ) -> None:
        super().__init__()
        self.in_channels, self.hidden, self.num_classes = in_channels, hidden, num_classes
        self.net = nn.Sequential(nn.Linear(in_channels, hidden), nn.ReLU(), nn.Dropout(dropout))
        self.mu = nn.Linear(hidden, num_classes)
        self.logvar = nn.Linear(hidden, num_classes)

    def forward(self, c: Tensor) -> tuple[Tensor, Tensor]:
        h = self.net(c)
        return self.mu(h), self.logvar(h)

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}({self.in_channels}, hidden={self.hidden})"


def predictive_uncertainty(logits_logvar: Tensor) -> Tensor:
    """SPEC step 9: mean over classes of the logit standard deviation, ``(B, C) -> (B,)``."""
    return torch.exp(0.5 * logits_logvar).mean(dim=-1)
