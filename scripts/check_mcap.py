#!/usr/bin/env python3
"""Reads an MCAP file written by `swarm export --mcap` with the `mcap` PyPI
package (an implementation other than the Rust writer's), prints its channels
and message counts, and checks them against expectations.

    python3 scripts/check_mcap.py RUN/run.mcap /robots=21 /shape=21 /metrics=20 /events=5 \
        --schema /robots=foxglove.SceneUpdate --schema /events=foxglove.Log

A message on a `jsonschema` channel must be JSON holding the top-level
fields its schema requires; one on a `protobuf` channel (Foxglove's
well-known messages, as the Foxglove SDK writes them) must decode with the
FileDescriptorSet the file carries into a message of its schema's name
(`mcap-protobuf-support`). Log times must not run backwards within a channel.
Exit 0 if everything holds, 1 on a mismatch (each printed), 2 on bad usage
or an unreadable file.
"""

import argparse
import json
import sys

try:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory
except ImportError as e:
    print(f"check_mcap: {e} (pip install mcap mcap-protobuf-support)", file=sys.stderr)
    sys.exit(2)


def pairs(items, what):
    out = {}
    for item in items:
        topic, sep, value = item.partition("=")
        if not sep or not topic:
            raise SystemExit(f"check_mcap: {what} takes TOPIC=VALUE, got {item!r}")
        out[topic] = value
    return out


def read(path):
    """Channels (topic -> (schema name, encodings, required fields)) and per
    topic the message count; problems found on the way."""
    channels, counts, last, problems = {}, {}, {}, []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            problems.append("the file has no summary section")
        else:
            for ch in summary.channels.values():
                schema = summary.schemas.get(ch.schema_id)
                required = []
                if schema is not None and schema.encoding == "jsonschema":
                    required = json.loads(schema.data).get("required", [])
                channels[ch.topic] = (
                    schema.name if schema else "",
                    schema.encoding if schema else "",
                    ch.message_encoding,
                    required,
                )
                counts[ch.topic] = 0
        protobuf = DecoderFactory()
        decoders = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if message.log_time < last.get(topic, 0):
                problems.append(f"{topic}: message {counts[topic]} goes back in time")
            last[topic] = message.log_time
            if channel.message_encoding == "protobuf":
                if topic not in decoders:
                    decoders[topic] = protobuf.decoder_for("protobuf", schema)
                try:
                    body = decoders[topic](message.data)
                except Exception as e:  # a message its schema cannot read
                    problems.append(f"{topic}: message {counts[topic]} does not decode ({e})")
                    continue
                if body.DESCRIPTOR.full_name != schema.name:
                    problems.append(f"{topic}: a {body.DESCRIPTOR.full_name}, not a {schema.name}")
                continue
            try:
                body = json.loads(message.data)
            except ValueError as e:
                problems.append(f"{topic}: message {counts[topic]} is not JSON ({e})")
                continue
            missing = [k for k in channels.get(topic, ("", "", "", []))[3] if k not in body]
            if missing:
                problems.append(f"{topic}: message {counts[topic]} lacks {', '.join(missing)}")
    return channels, counts, problems


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file")
    ap.add_argument("counts", nargs="*", metavar="TOPIC=COUNT", help="expected messages on a topic")
    ap.add_argument("--schema", action="append", default=[], metavar="TOPIC=NAME", help="expected schema name")
    args = ap.parse_args()
    want_counts = pairs(args.counts, "a count")
    want_schemas = pairs(args.schema, "--schema")
    try:
        channels, counts, problems = read(args.file)
    except Exception as e:  # a damaged file: say so, not a traceback
        print(f"check_mcap: {args.file}: cannot read: {e}", file=sys.stderr)
        return 2
    for topic in sorted(counts):
        name, schema_enc, msg_enc, _ = channels.get(topic, ("?", "?", "?", []))
        print(f"{topic:<10} {counts[topic]:>6} messages  {name} ({schema_enc}/{msg_enc})")
    for topic, want in want_counts.items():
        if not want.isdigit():
            raise SystemExit(f"check_mcap: the count of {topic} is not a number: {want!r}")
        got = counts.get(topic)
        if got is None:
            problems.append(f"{topic}: no such channel")
        elif got != int(want):
            problems.append(f"{topic}: {got} messages, expected {want}")
    for topic, want in want_schemas.items():
        got = channels.get(topic, (None,))[0]
        if got != want:
            problems.append(f"{topic}: schema {got!r}, expected {want!r}")
    for p in problems:
        print(f"mismatch: {p}", file=sys.stderr)
    print("ok" if not problems else f"{len(problems)} mismatches")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
