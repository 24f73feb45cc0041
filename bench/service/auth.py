"""Bearer tokens with roles, stored hashed (SHA-256 of a 256-bit random token) in a JSON file.

Each token has a short public id (the first 8 hex digits of its digest) that names it in
listings, revocations and the audit trail, an optional label, its creation time and when it was
last used. Revoking removes it from the file; the next request with it gets 401, because every
request reads the file. The service never writes the tokens file: last use goes to a file of its
own beside it (``<tokens>.used.json``), so a revocation can never be overwritten.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import secrets
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

__all__ = ["ROLES", "SESSION_COOKIE", "Principal", "Role", "TokenStore", "may"]

Role = Literal["display", "viewer", "operator", "admin"]
#: Each role has the rights of those below it: a display reads the pilot's page (``/pilot``)
#: and nothing else, a viewer reads everything.
ROLES: dict[str, int] = {"display": 0, "viewer": 1, "operator": 2, "admin": 3}

#: The control-room page's sign-in cookie (HttpOnly, SameSite=Strict, for the browser session).
SESSION_COOKIE = "bdft_token"
_LAST_USED_RESOLUTION_S = 60.0  # the file is rewritten at most this often per token


def may(role: str, min_role: str) -> bool:
    """Whether ``role`` has at least the rights of ``min_role``."""
    return ROLES.get(role, -1) >= ROLES[min_role]


def _digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


@dataclass(frozen=True)
class Principal:
    """Who makes a request: the token's public id, role and label."""

    token_id: str
    role: str
    label: str = ""


class TokenStore:
    """Tokens file: ``{"tokens": [{"sha256", "role", "label", "created", "last_used"}]}``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.used_path = self.path.with_name(self.path.stem + ".used.json")
        self._lock = threading.Lock()
        self._used: dict[str, float] = {}

    def _load(self) -> list[dict]:
        if not self.path.exists():
            return []
        try:
            doc = json.loads(self.path.read_text())
            return list(doc["tokens"])
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ValueError(f"{self.path}: not a tokens file ({exc})") from exc

    def _save(self, tokens: list[dict]) -> None:
        _write_private(self.path, {"tokens": tokens})

    def _last_used(self) -> dict[str, float]:
        try:
            return {str(k): float(v) for k, v in json.loads(self.used_path.read_text()).items()}
        except (OSError, ValueError, TypeError, AttributeError):
            return {}

    def add(self, role: Role, label: str = "") -> str:
        """Create a token with ``role``; the token itself is returned once and never stored."""
        if role not in ROLES:
            raise ValueError(f"role must be one of {', '.join(ROLES)}")
        if len(label) > 64:
            raise ValueError("label: at most 64 characters")
        token = secrets.token_urlsafe(32)
        with self._lock:
            tokens = self._load()
            tokens.append({"sha256": _digest(token), "role": role, "label": label,
                           "created": time.time()})
            self._save(tokens)
        return token

    @staticmethod
    def public_id(entry: dict) -> str:
        return str(entry.get("sha256", ""))[:8]

    @classmethod
    def id_of(cls, token: str) -> str:
        """The public id of a token (it need not be stored)."""
        return cls.public_id({"sha256": _digest(token)})

    def list(self) -> list[dict]:
        """Every token's public id, role, label, created and last used (epoch seconds)."""
        used = self._last_used()
        return [{"id": self.public_id(e), "role": e.get("role"), "label": e.get("label", ""),
                 "created": e.get("created"), "last_used": used.get(self.public_id(e))}
                for e in self._load()]

    def revoke(self, token_id: str) -> bool:
        """Remove the token with this public id; False if there is none."""
        with self._lock:
            tokens = self._load()
            kept = [e for e in tokens if self.public_id(e) != token_id]
            if len(kept) == len(tokens):
                return False
            self._save(kept)
            return True

    def authenticate(self, token: str) -> Principal | None:
        """The principal a token stands for (None if unknown or revoked); notes the use."""
        digest = _digest(token)
        for entry in self._load():
            if hmac.compare_digest(entry.get("sha256", ""), digest):
                principal = Principal(self.public_id(entry), str(entry.get("role")),
                                      str(entry.get("label", "")))
                self._note_use(principal.token_id)
                return principal
        return None

    def _note_use(self, token_id: str) -> None:
        now = time.time()
        with self._lock:
            if now - self._used.get(token_id, 0.0) <= _LAST_USED_RESOLUTION_S:
                return
            self._used[token_id] = now
            used = self._last_used()
            used[token_id] = now
            try:
                _write_private(self.used_path, used)
            except OSError:
                pass  # last use is a convenience; authentication never fails on it

    def role_of(self, token: str) -> str | None:
        p = self.authenticate(token)
        return p.role if p else None


def _write_private(path: Path, doc: object) -> None:
    """Write JSON atomically, readable by the owner only."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    tmp.chmod(0o600)
    tmp.replace(path)
