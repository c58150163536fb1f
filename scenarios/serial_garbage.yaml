# 1 % of serial bytes corrupted both ways: framing and CRC reject them, retries deliver.
version: 1
name: serial_garbage
description: EBS payload serial line corrupts 1 % of bytes for the whole run.
seed: 35
faults:
- kind: payload_fault
  target: ebs
  fault: corrupt_bytes:0.01
  when: {at_s: 0.0}
expect:
  outcome: [delivered, returning]
