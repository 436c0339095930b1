#!/usr/bin/env bash
# Refreshes the vendored plotly.js bundle of `oar view` from the npm registry: the gl3d partial bundle (3D scatter,
# lines and cones: all the view draws) is a third of the full bundle's size, which keeps a 50-object view.html
# within its size budget. Change VERSION and run this script to move to another release; commit the result.
set -euo pipefail
VERSION=4.1.1
cd "$(dirname "$0")"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
(cd "$work" && npm pack --silent "plotly.js-gl3d-dist-min@$VERSION" > /dev/null && tar -xzf ./*.tgz)
cp "$work/package/plotly-gl3d.min.js" plotly-gl3d.min.js
cp "$work/package/LICENSE" LICENSE.plotly
echo "plotly.js-gl3d-dist-min $VERSION: $(wc -c < plotly-gl3d.min.js) bytes"
