#!/usr/bin/env bash
# Regenerate config/damper.yaml's body and docs/PARAMETERS.md's table from damper_ros/core/params.py.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
py="${PYTHON:-python3}"
cfg_head="$(sed -n '/^damper_node:/q;p' config/damper.yaml)"
{ printf '%s\n' "$cfg_head"; "$py" -m damper_ros.core.params --yaml; } > config/damper.yaml.new
mv config/damper.yaml.new config/damper.yaml
doc_head="$(sed -n '/^| name |/q;p' docs/PARAMETERS.md)"
{ printf '%s\n\n' "$doc_head"; "$py" -m damper_ros.core.params; } > docs/PARAMETERS.md.new
mv docs/PARAMETERS.md.new docs/PARAMETERS.md
