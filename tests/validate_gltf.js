// Validate a glTF / GLB file with the Khronos glTF-Validator; prints its JSON report.
// Usage: NODE_PATH=.venv/node/node_modules node tests/validate_gltf.js FILE
const fs = require("fs");
const validator = require("gltf-validator");

const data = new Uint8Array(fs.readFileSync(process.argv[2]));
validator
  .validateBytes(data)
  .then((report) => console.log(JSON.stringify(report)))
  .catch((error) => {
    console.error(error);
    process.exit(2);
  });
