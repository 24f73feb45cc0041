"""Bearer tokens with roles, stored hashed (SHA-256 of a 256-bit random token) in a JSON file."""

from __future__ import annotations

import hashlib
import hmac
import json
import secrets
import time
from pathlib import Path
from typing import Literal

__all__ = ["ROLES", "TokenStore", "Role"]

Role = Literal["viewer", "operator", "admin"]
ROLES: dict[str, int] = {"viewer": 0, "operator": 1, "admin": 2}


def _digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


class TokenStore:
    """Tokens file: ``{"tokens": [{"sha256": ..., "role": ..., "created": ...}]}``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def _load(self) -> list[dict]:
        if not self.path.exists():
            return []
        try:
            doc = json.loads(self.path.read_text())
            return list(doc["tokens"])
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ValueError(f"{self.path}: not a tokens file ({exc})") from exc

    def add(self, role: Role) -> str:
        """Create a token with ``role``; the token itself is returned once and never stored."""
        if role not in ROLES:
            raise ValueError(f"role must be one of {', '.join(ROLES)}")
        token = secrets.token_urlsafe(32)
        tokens = self._load()
        tokens.append({"sha256": _digest(token), "role": role, "created": time.time()})
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"tokens": tokens}, indent=1))
        tmp.chmod(0o600)
        tmp.replace(self.path)
        return token

    def role_of(self, token: str) -> str | None:
        digest = _digest(token)
        for entry in self._load():
            if hmac.compare_digest(entry.get("sha256", ""), digest):
                return entry.get("role")
        return None
