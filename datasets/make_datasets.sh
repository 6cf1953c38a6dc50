#!/usr/bin/env bash
# Regenerates the demo logs in this folder with `ftaudit simulate` (deterministic, seeded).
set -euo pipefail
cd "$(dirname "$0")"
ftaudit simulate demo.mcap --robot lwa4d --duration 15 --rest 4 --rate 1000 --seed 1 --noise realistic \
    --clock-offset-ms 2.0 --force
