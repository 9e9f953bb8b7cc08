#!/usr/bin/env python3
"""Validate every JSON message of an MCAP file against the JSON Schema of its channel.

    schema_check.py FILE.mcap    # prints one JSON object: messages and failures per topic

Uses the Python mcap library to read and the jsonschema package (the reference validator) with
the draft a schema names (2020-12 for rotorwatch's own). Exit status 1 if any message fails.
"""
import json
import sys

import jsonschema
from mcap.reader import make_reader


def main(path):
    checked, failures = {}, {}
    validators = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != "json":
                continue
            if schema is None or schema.encoding != "jsonschema":
                failures.setdefault(channel.topic, []).append("no jsonschema schema")
                continue
            if schema.id not in validators:
                s = json.loads(schema.data)
                cls = jsonschema.validators.validator_for(s, default=jsonschema.Draft202012Validator)
                cls.check_schema(s)
                validators[schema.id] = cls(s)
            v = validators[schema.id]
            doc = json.loads(message.data)
            checked[channel.topic] = checked.get(channel.topic, 0) + 1
            for e in v.iter_errors(doc):
                failures.setdefault(channel.topic, []).append(f"{'/'.join(map(str, e.absolute_path))}: {e.message}")
    print(json.dumps({"checked": checked, "failures": {k: v[:5] for k, v in failures.items()}}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
