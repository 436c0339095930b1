#!/usr/bin/env bash
# Rebuilds the vendored three.js of `oar view` from the npm registry. three ships ES modules only and the page is
# one file with its scripts inline, so esbuild bundles the classes view.js uses (three-entry.js) into one minified
# script that sets the global THREE. Change a VERSION and run this script to move to another release; commit the
# result.
set -euo pipefail
THREE_VERSION=0.187.0
ESBUILD_VERSION=0.28.2
cd "$(dirname "$0")"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
(cd "$work" && npm pack --silent "three@$THREE_VERSION" > /dev/null && tar -xzf ./*.tgz && mkdir node_modules \
  && mv package node_modules/three)
cp three-entry.js "$work/"
(cd "$work" && npx --yes "esbuild@$ESBUILD_VERSION" three-entry.js --bundle --format=iife --global-name=THREE \
  --minify --log-level=warning --outfile=three-view.min.js)
cp "$work/three-view.min.js" three-view.min.js
cp "$work/node_modules/three/LICENSE" LICENSE.three
echo "three $THREE_VERSION: $(wc -c < three-view.min.js) bytes"
