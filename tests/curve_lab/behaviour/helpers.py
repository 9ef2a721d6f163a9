"""What more than one behavioural test module needs: the checkpoint the service ships."""

from __future__ import annotations

from pathlib import Path

from service.settings import Settings

# Whatever ``service/settings.py`` serves by default is the shipped checkpoint.
SHIPPED_CHECKPOINT = Path(Settings.model_fields["checkpoint"].default)
