"""What a robot puts in every message it publishes instead of its token
(`swarm_transport::admission::proof`): SipHash-2-4 of its publisher's id
(16 bytes, little-endian) keyed with the token and the slot (8 bytes each,
little-endian). Whoever reads it in shared memory learns nothing of the
token and cannot use it from another publisher."""

MASK = (1 << 64) - 1


def _rotl(x, b):
    return ((x << b) | (x >> (64 - b))) & MASK


def _round(v0, v1, v2, v3):
    v0 = (v0 + v1) & MASK
    v1 = _rotl(v1, 13) ^ v0
    v0 = _rotl(v0, 32)
    v2 = (v2 + v3) & MASK
    v3 = _rotl(v3, 16) ^ v2
    v0 = (v0 + v3) & MASK
    v3 = _rotl(v3, 21) ^ v0
    v2 = (v2 + v1) & MASK
    v1 = _rotl(v1, 17) ^ v2
    v2 = _rotl(v2, 32)
    return v0, v1, v2, v3


def siphash24(key, data):
    """SipHash-2-4 of `data` (bytes) under the 16-byte `key`, as an int."""
    k0 = int.from_bytes(key[:8], "little")
    k1 = int.from_bytes(key[8:16], "little")
    v0 = k0 ^ 0x736F6D6570736575
    v1 = k1 ^ 0x646F72616E646F6D
    v2 = k0 ^ 0x6C7967656E657261
    v3 = k1 ^ 0x7465646279746573
    tail = len(data) % 8
    for i in range(0, len(data) - tail, 8):
        m = int.from_bytes(data[i : i + 8], "little")
        v3 ^= m
        v0, v1, v2, v3 = _round(*_round(v0, v1, v2, v3))
        v0 ^= m
    b = ((len(data) & 0xFF) << 56) | int.from_bytes(data[len(data) - tail :], "little")
    v3 ^= b
    v0, v1, v2, v3 = _round(*_round(v0, v1, v2, v3))
    v0 ^= b
    v2 ^= 0xFF
    for _ in range(4):
        v0, v1, v2, v3 = _round(v0, v1, v2, v3)
    return v0 ^ v1 ^ v2 ^ v3


def proof(token, slot, publisher):
    """The proof of robot `slot` holding `token`, publishing from the
    publisher whose id value is `publisher`."""
    key = token.to_bytes(8, "little") + slot.to_bytes(8, "little")
    return siphash24(key, publisher.to_bytes(16, "little"))


if __name__ == "__main__":
    # The vector `swarm_transport::admission`'s test checks.
    print(hex(proof(0x0123456789ABCDEF, 3, 0x00112233445566778899AABBCCDDEEFF)))
