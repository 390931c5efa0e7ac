// node validate_gltf.cjs VALIDATOR_DIR FILE.glb|FILE.gltf -> the Khronos validator's JSON report
const fs = require("fs");
const path = require("path");
const validator = require(path.resolve(process.argv[2], "node_modules", "gltf-validator"));
const file = process.argv[3];
const opts = {
  uri: path.basename(file),
  maxIssues: 1000,
  externalResourceFunction: (uri) => new Promise((resolve, reject) => {
    fs.readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)), (err, data) =>
      err ? reject(err.toString()) : resolve(new Uint8Array(data)));
  }),
};
const bytes = new Uint8Array(fs.readFileSync(file));
const run = file.endsWith(".gltf")
  ? validator.validateString(new TextDecoder().decode(bytes), opts)
  : validator.validateBytes(bytes, opts);
run.then((report) => { process.stdout.write(JSON.stringify(report)); })
  .catch((e) => { process.stderr.write(String(e)); process.exit(1); });
