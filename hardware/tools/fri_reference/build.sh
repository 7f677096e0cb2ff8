#!/usr/bin/env bash
# Build the reference recorder against KUKA's FRI 1.15 client SDK (not in
# this repository). Usage: build.sh SDK_DIR [OUT]
#   SDK_DIR: the extracted FRI-Client-SDK_Cpp (holds include/ and src/)
#   OUT: the binary (default: ./probe_client)
set -euo pipefail
sdk=${1:?usage: build.sh SDK_DIR [OUT]}
out=${2:-./probe_client}
here=$(cd "$(dirname "$0")" && pwd)
obj=$(mktemp -d)
trap 'rm -rf "$obj"' EXIT
# the SDK's own flags (build/GNUMake/tools.mak)
flags=(-O2 -DHAVE_SOCKLEN_T '-DPB_SYSTEM_HEADER="pb_syshdr.h"' -DPB_FIELD_16BIT -DHAVE_STDINT_H -DHAVE_STDDEF_H
       -DHAVE_STDBOOL_H -DHAVE_STDLIB_H -DHAVE_STRING_H)
inc=(-I"$sdk/include" -I"$sdk/src/base" -I"$sdk/src/protobuf" -I"$sdk/src/protobuf_gen" -I"$sdk/src/nanopb-0.2.8")
for c in "$sdk"/src/nanopb-0.2.8/pb_encode.c "$sdk"/src/nanopb-0.2.8/pb_decode.c \
         "$sdk"/src/protobuf_gen/FRIMessages.pb.c "$sdk"/src/protobuf/pb_frimessages_callbacks.c; do
  gcc "${flags[@]}" "${inc[@]}" -c "$c" -o "$obj/$(basename "$c").o"
done
for c in "$sdk"/src/base/*.cpp "$sdk"/src/client_lbr/*.cpp "$sdk"/src/protobuf/*.cpp "$sdk"/src/client_trafo/*.cpp; do
  g++ "${flags[@]}" "${inc[@]}" -c "$c" -o "$obj/$(basename "$c").o"
done
g++ "${flags[@]}" "${inc[@]}" "$here/probe_client.cpp" "$obj"/*.o -o "$out"
echo "built $out"
