"""The training objective of :func:`~mocapkit.fill.lstm.train`: batches to tensors, the loss
(Eqs. 6-7 plus the bone-length term) and one optimiser step."""

from __future__ import annotations

import numpy as np

from mocapkit.fill.lstm._skeleton import BoneTree


class Objective:
    """Batches to tensors, the loss, and one optimiser step of a :class:`GapLSTM`.

    Parameters
    ----------
    net : GapLSTM
        Its ``mean``/``std`` buffers normalise the features.
    tree : BoneTree
    reference : (M,) ndarray
        Reference bone lengths (mm) of the standardisation.
    representation : {"bone", "raw"}
    bone_weight : float
        Weight of the bone-length term.
    noise : float
        ``alpha`` of Eq. 7: Gaussian noise (in standard deviations) on visible inputs.
    device : str
    """

    def __init__(
        self,
        net,
        tree: BoneTree,
        reference: np.ndarray,
        representation: str,
        bone_weight: float,
        noise: float,
        device: str = "cpu",
    ):
        import torch

        self.torch, self.net, self.device = torch, net, device
        self.rep, self.bone_w, self.noise = representation, float(bone_weight), float(noise)
        self.n_markers = tree.n_markers
        self.ref = torch.tensor(reference, dtype=torch.float32, device=device)
        self.bones = torch.tensor(tree.bones, device=device)
        self.parent = torch.tensor(np.where(tree.parent >= 0, tree.parent, 0), device=device)

    def _t(self, a: np.ndarray, dtype=None):
        return self.torch.as_tensor(a, dtype=dtype or self.torch.float32, device=self.device)

    def tensors(self, batch):
        """(inputs, known inputs, targets, known targets) of a sampler batch as tensors:
        normalised features (zero where unknown) and (B, T, M) bool flags."""
        torch, net = self.torch, self.net
        xin, kin, xt, kt = batch
        B, T, M = *xin.shape[:2], self.n_markers
        has = self._t(np.isfinite(xin).reshape(B, T, 3 * M), torch.bool)
        z_in = (self._t(np.nan_to_num(xin)).reshape(B, T, 3 * M) - net.mean) / net.std
        z_t = (self._t(xt).reshape(B, T, 3 * M) - net.mean) / net.std
        return (
            torch.where(has, z_in, 0.0),
            self._t(kin, torch.bool),
            z_t,
            self._t(kt, torch.bool),
        )

    def losses(self, pred, kin, zt, kt):
        """Feature MSE over all known targets, plus over the hidden ones; the bone term."""
        torch, net = self.torch, self.net
        B, T, _ = pred.shape
        err = ((pred - zt) ** 2).reshape(B, T, -1, 3).sum(3)
        hidden = kt & ~kin
        fit = err[kt].mean() + (err[hidden].mean() if hidden.any() else 0.0)
        bone = torch.zeros((), device=self.device)
        if self.bone_w > 0:
            f = net.denormalize(pred).reshape(B, T, -1, 3)
            if self.rep == "bone":  # Eq. 4: sum |F2| over a bone = L^2 after standardising
                s = f.abs().sum(3) / self.ref.clamp_min(1e-6) ** 2
                bone = ((s - 1.0) ** 2)[:, :, self.bones].mean()
            else:
                ft = net.denormalize(zt).reshape(B, T, -1, 3)
                lp = (f - f[:, :, self.parent]).norm(dim=3)
                lt = (ft - ft[:, :, self.parent]).norm(dim=3)
                bone = (((lp - lt) / self.ref.clamp_min(1e-6)) ** 2)[:, :, self.bones].mean()
        return fit, bone

    def step(self, opt, batch) -> tuple[float, float, float]:
        """One optimiser step on a sampler batch; returns (loss, fit, bone)."""
        torch = self.torch
        zin, kin, zt, kt = self.tensors(batch)
        zin = torch.where(
            kin.repeat_interleave(3, dim=2), zin + self.noise * torch.randn_like(zin), zin
        )  # Eq. 7
        fit, bone = self.losses(self.net(zin, (~kin).float()), kin, zt, kt)
        loss = fit + self.bone_w * bone
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), 1.0)
        opt.step()
        return loss.item(), float(fit.detach()), float(bone.detach())
