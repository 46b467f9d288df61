"""Checking an EC record (or a bare draw record) against the service's public key."""

from __future__ import annotations

import httpx
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from app.ta.records import STEP_RECORD_SCHEMA, signature_problems, verify_chain, verify_record
from app.ta.sampling import verify_draw
from app.ta.signing import load_public_key


def published_key(base_url: str, key_id: str | None) -> Ed25519PublicKey:
    keys = httpx.get(f"{base_url.rstrip('/')}/api/v1/keys", timeout=30.0).raise_for_status().json()["keys"]
    for key in keys:
        if key_id is None or key["key_id"] == key_id:
            return load_public_key(key["public_key_base64"])
    raise LookupError(f"the service at {base_url} publishes no key with id {key_id}")


def verify_document(document: dict, public_key: Ed25519PublicKey) -> tuple[list[str], str]:
    """Problems found (empty when valid) and a one-line description of what was checked.

    Accepts an EC record, the ``/notifications/{id}`` answer that wraps one, a ``/results/{id}``
    answer (whose ``sampling`` holds the draw record), a life-cycle step's record, or a family's chain of
    records: a list of them, or the ``/cases/{family}`` answer."""
    records = chain_of(document)
    if records is not None:
        steps = [record.get("step", "correlated") for record in records]
        family = records[0].get("family_id") if records else None
        return verify_chain(records, public_key), (
            f"chain of {len(records)} records of family {family} ({', '.join(steps)}), each linked to the one "
            "before it and to the first EC record"
        )
    if "record" in document and "record_sha256" in document:
        document = document["record"]
    if document.get("schema") == STEP_RECORD_SCHEMA:
        return signature_problems(document, public_key), (
            f"life-cycle record {document['record_id']} (family {document['family_id']}, step {document['step']}); "
            "its links are checked with the family's chain"
        )
    if "schema" in document and "draw" in document:
        draw = document["draw"]
        return verify_record(document, public_key), (
            f"EC record {document['record_id']} (family {document['family_id']}): draw {draw['draw']}, "
            f"sampled {draw['sampled']}"
        )
    sampling = document.get("sampling", document)
    if "record" not in sampling or "signature" not in sampling:
        return ["the file holds neither an EC record nor a signed draw"], "nothing"
    problems = verify_draw(
        public_key, sampling["record"], sampling["signature"], sampling["draw"], sampling["sampled"]
    )
    return (
        problems,
        f"draw of family {sampling['record']['family_id']}: {sampling['draw']}, sampled {sampling['sampled']}",
    )


def chain_of(document) -> list[dict] | None:
    """The records of a family's chain given as a list or as a ``/cases/{family}`` answer, else None."""
    if isinstance(document, list):
        return [item.get("record", item) if "record_sha256" in item else item for item in document]
    if isinstance(document.get("records"), list) and "family_id" in document:
        return [item["record"] for item in document["records"]]
    return None
