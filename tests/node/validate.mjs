// Validate glTF/GLB files with the Khronos glTF-Validator; print one JSON report per file.
//   node validate.mjs FILE [FILE ...]
import fs from 'node:fs';
import path from 'node:path';
import validator from 'gltf-validator';

const reports = [];
for (const file of process.argv.slice(2)) {
	const data = new Uint8Array(fs.readFileSync(file));
	const dir = path.dirname(file);
	const report = await validator.validateBytes(data, {
		uri: path.basename(file),
		maxIssues: 200,
		externalResourceFunction: (uri) => new Promise((resolve, reject) => {
			try { resolve(new Uint8Array(fs.readFileSync(path.join(dir, decodeURIComponent(uri))))); }
			catch (e) { reject(e.toString()); }
		}),
	});
	reports.push({ file, issues: report.issues });
}
process.stdout.write(JSON.stringify(reports, null, 1) + '\n');
