"""API keys: one lab per key; a key sees only its own lab's acquisitions.

A key is ``sfk_`` + 32 random bytes (URL-safe base64). Only its SHA-256 is
stored, so a stolen database gives no working key. Keys are made with
``slabfit keys create LAB`` and shown once.
"""

from __future__ import annotations

import hashlib
import secrets

from sqlalchemy import select

from slabfit.service.database import ApiKey, Lab

__all__ = ["create_key", "lab_for_key", "revoke_key", "list_keys", "KEY_PREFIX"]

KEY_PREFIX = "sfk_"


def _digest(key: str) -> str:
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def create_key(session, lab_name: str) -> str:
    """A new key for ``lab_name`` (the lab is made if new); returns the key (shown once)."""
    lab_name = lab_name.strip()
    if not lab_name or len(lab_name) > 200:
        raise ValueError("a lab name must have 1 to 200 characters")
    lab = session.scalar(select(Lab).where(Lab.name == lab_name))
    if lab is None:
        lab = Lab(name=lab_name)
        session.add(lab)
        session.flush()
    key = KEY_PREFIX + secrets.token_urlsafe(32)
    session.add(ApiKey(lab_id=lab.id, key_sha256=_digest(key)))
    session.commit()
    return key


def lab_for_key(session, key: str | None) -> Lab | None:
    """The lab a valid, unrevoked key belongs to, else None."""
    if not key or not key.startswith(KEY_PREFIX) or len(key) > 200:
        return None
    row = session.scalar(select(ApiKey).where(ApiKey.key_sha256 == _digest(key)))
    if row is None or row.revoked:
        return None
    return row.lab


def revoke_key(session, key: str) -> bool:
    row = session.scalar(select(ApiKey).where(ApiKey.key_sha256 == _digest(key)))
    if row is None:
        return False
    row.revoked = True
    session.commit()
    return True


def list_keys(session) -> list[dict]:
    """Every key's lab, creation time and state (the keys themselves are not stored)."""
    rows = session.execute(select(ApiKey, Lab).join(Lab, ApiKey.lab_id == Lab.id)).all()
    return [{"lab": lab.name, "key_sha256_prefix": key.key_sha256[:12], "created_at": key.created_at,
             "revoked": key.revoked} for key, lab in rows]
