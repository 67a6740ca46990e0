"""The neutral core every layer may import: errors, message types and topic names, the plan
record, SO(3) math and typed scene parameters. It imports no other inhand package."""
