#!/usr/bin/env bash
# Refresh the vendored three.js under src/dynsurf/deploy/web/vendor/three/ from npm.
#
#   scripts/vendor_js.sh            # the pinned version below
#   scripts/vendor_js.sh 0.188.0    # another version (then update THREE_VERSION and commit)
#
# three.js (MIT) no longer ships minified builds on npm, so the script bundles
# build/three.module.js (which imports build/three.core.js) into ONE minified ES module with
# esbuild, and minifies the few example modules the page and the GLB test import
# (OrbitControls, GLTFLoader and the utils GLTFLoader imports) in place, keeping their relative
# paths so their `../utils/...` imports still resolve. Bare `three` imports stay external: the
# page maps "three" to build/three.module.min.js with an import map. Licence comments are kept.
# Needs node + npm (network access to the npm registry). Nothing else in the repo is touched.
set -euo pipefail
THREE_VERSION="${1:-0.187.0}"
ESBUILD_VERSION="0.25.12"
cd "$(dirname "$0")/.."
dest=src/dynsurf/deploy/web/vendor/three
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

(cd "$tmp" && npm pack --silent "three@${THREE_VERSION}" >/dev/null && tar xzf three-*.tgz)
(cd "$tmp" && npm install --silent --no-save --no-audit --no-fund "esbuild@${ESBUILD_VERSION}" >/dev/null)
pkg="$tmp/package"
esbuild="$tmp/node_modules/.bin/esbuild"

# The example modules we ship; every relative import they make must be in this list.
examples=(
  controls/OrbitControls.js
  loaders/GLTFLoader.js
  utils/BufferGeometryUtils.js
  utils/SkeletonUtils.js
)
for f in "${examples[@]}"; do
  { grep -oE "from '\.[^']+'" "$pkg/examples/jsm/$f" || true; } | sed -E "s/from '(.*)'/\1/" | while read -r rel; do
    want="$(cd "$(dirname "$pkg/examples/jsm/$f")" && realpath -m "$rel")"
    want="${want#"$pkg/examples/jsm/"}"
    printf '%s\n' "${examples[@]}" | grep -qx "$want" || {
      echo "vendor_js.sh: $f imports $rel ($want), which is not vendored: add it to examples" >&2
      exit 1
    }
  done
done

rm -rf "$dest"
mkdir -p "$dest/build" "$dest/examples/jsm"
"$esbuild" "$pkg/build/three.module.js" --bundle --format=esm --minify \
  --legal-comments=inline --log-level=warning --outfile="$dest/build/three.module.min.js"
for f in "${examples[@]}"; do
  mkdir -p "$dest/examples/jsm/$(dirname "$f")"
  "$esbuild" "$pkg/examples/jsm/$f" --format=esm --minify --legal-comments=inline \
    --log-level=warning --outfile="$dest/examples/jsm/$f"
done
cp "$pkg/LICENSE" "$dest/LICENSE"
echo "$THREE_VERSION" > "$dest/VERSION"
echo "vendored three@${THREE_VERSION} into $dest:"
du -ab "$dest" | sort -k2
