"""One owner of a pybullet DIRECT client: connect once, disconnect on close or garbage collection."""
from __future__ import annotations


class PybulletClient:
    """Mixin for objects holding ``self._pb`` (the pybullet module) and ``self.client`` (its id)."""

    client = None

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        if getattr(self, "client", None) is not None:
            try:
                self._pb.disconnect(physicsClientId=self.client)
            except Exception:  # noqa: BLE001 - already gone
                pass
            self.client = None

    def __del__(self):
        self.close()
