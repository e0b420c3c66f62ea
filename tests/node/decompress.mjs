// Writes an uncompressed copy of a Draco- or meshopt-compressed glTF, decoded by glTF-Transform
// with its own decoders (draco3dgltf, meshoptimizer's JS/WASM): the tests' independent reading
// of the compressed files.   node decompress.mjs IN OUT
import { NodeIO } from "@gltf-transform/core";
import { ALL_EXTENSIONS } from "@gltf-transform/extensions";
import draco3d from "draco3dgltf";
import { MeshoptDecoder } from "meshoptimizer";

const [input, output] = process.argv.slice(2);
await MeshoptDecoder.ready;
const io = new NodeIO().registerExtensions(ALL_EXTENSIONS).registerDependencies({
  "draco3d.decoder": await draco3d.createDecoderModule(),
  "meshopt.decoder": MeshoptDecoder,
});
const doc = await io.read(input);
for (const ext of doc.getRoot().listExtensionsUsed()) {
  if (["KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression"].includes(ext.extensionName)) {
    ext.dispose();
  }
}
await io.write(output, doc);
