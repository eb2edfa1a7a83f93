"""The frozen DPO reference both built-in generators keep beside their trained model."""

from __future__ import annotations

import copy


class FrozenReference:
    """Mixin: ``snapshot_reference`` and ``denoising_error`` over a subclass's ``_error(model, ...)``.

    The subclass has ``self.model`` (a torch module), ``self.reference_model`` (None until a
    snapshot), ``self._torch`` and ``_error(model, motions, conditions, timesteps, noise)``.
    """

    def snapshot_reference(self) -> None:
        """Freeze a deep copy of the current weights (eval mode, no gradients) as the DPO reference."""
        ref = copy.deepcopy(self.model)
        ref.eval()
        for q in ref.parameters():
            q.requires_grad_(False)
        self.reference_model = ref

    def denoising_error(self, motions, conditions, timesteps, noise, *, reference: bool = False):
        """Per-sample denoising error (B,) of the model, or of the frozen reference (without gradients)."""
        if not reference:
            return self._error(self.model, motions, conditions, timesteps, noise)
        if self.reference_model is None:
            raise ValueError("no reference model: call snapshot_reference() first")
        with self._torch.no_grad():
            return self._error(self.reference_model, motions, conditions, timesteps, noise)
