// Checks GLB clips with the Khronos glTF validator, loads them with three.js' own GLTFLoader and
// plays each one's animation with its own AnimationMixer, for tests/clips.rs: the validator's
// counts and first messages; at every key time, the world position of every skin joint (in skin
// order, which motionlake writes as the lake's joint order); and how far each bone mesh apex,
// skinned by three (SkinnedMesh.getVertexPosition), lies from the joint it is bound to.
//
//   MOTIONLAKE_NODE_MODULES=DIR node tests/js/sample_glb.mjs a.glb b.glb ...
//
// DIR is the node_modules folder that holds three and gltf-validator (the Makefile installs
// pinned versions into $(SETUP_DIR)/node/node_modules). Prints one JSON object per file, one per line.
import { readFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import { join } from 'node:path';
import { pathToFileURL } from 'node:url';

const modules = process.env.MOTIONLAKE_NODE_MODULES;
if (!modules) {
  console.error('MOTIONLAKE_NODE_MODULES is not set (the node_modules folder with three and gltf-validator in it)');
  process.exit(2);
}
const url = (p) => pathToFileURL(join(modules, p)).href;
// The package's own entry, so GLTFLoader's `import ... from 'three'` gets this same module.
const THREE = await import(url('three/build/three.module.js'));
const { GLTFLoader } = await import(url('three/examples/jsm/loaders/GLTFLoader.js'));
const validator = createRequire(join(modules, 'noop.js'))('gltf-validator');

for (const file of process.argv.slice(2)) {
  const bytes = readFileSync(file);
  const report = await validator.validateBytes(new Uint8Array(bytes), { maxIssues: 20 });
  const issues = report.issues;
  const buffer = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
  const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(buffer, '', resolve, reject));
  const parser = gltf.parser;
  const byNode = new Map();
  const meshes = [];
  gltf.scene.traverse((o) => {
    const a = parser.associations.get(o);
    if (a && a.nodes !== undefined && !byNode.has(a.nodes)) byNode.set(a.nodes, o);
    if (o.isSkinnedMesh) meshes.push(o);
  });
  const joints = parser.json.skins[0].joints.map((i) => byNode.get(i));
  if (joints.some((j) => !j || !j.isBone)) throw new Error(`${file}: a skin joint is not a THREE.Bone`);
  if (meshes.length !== 1) throw new Error(`${file}: ${meshes.length} skinned meshes, expected 1`);
  const mesh = meshes[0];
  const clip = gltf.animations[0];
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const action = mixer.clipAction(clip);
  // Once, held at the end: LoopRepeat would wrap the last key (t = duration) to the first.
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.play();
  const times = Array.from(clip.tracks[0].times);
  if (!clip.tracks.every((t) => t.times.length === times.length)) throw new Error(`${file}: tracks with different key times`);

  const skinIndex = mesh.geometry.getAttribute('skinIndex');
  const frames = [];
  let skinError = 0;
  const p = new THREE.Vector3();
  const q = new THREE.Vector3();
  for (const t of times) {
    action.enabled = true;
    action.paused = false;
    mixer.setTime(t);
    gltf.scene.updateMatrixWorld(true);
    const row = [];
    for (const j of joints) {
      j.getWorldPosition(p);
      row.push(p.x, p.y, p.z);
    }
    frames.push(row);
    // Every bone mesh's first apex sits on the joint it is bound to.
    for (let v = 0; v < skinIndex.count; v += 6) {
      mesh.getVertexPosition(v, p).applyMatrix4(mesh.matrixWorld);
      joints[skinIndex.getX(v)].getWorldPosition(q);
      skinError = Math.max(skinError, p.distanceTo(q));
    }
  }
  console.log(JSON.stringify({
    file,
    three: THREE.REVISION,
    validator: { version: report.validatorVersion, errors: issues.numErrors, warnings: issues.numWarnings, infos: issues.numInfos, hints: issues.numHints, messages: issues.messages },
    name: clip.name,
    duration: clip.duration,
    tracks: clip.tracks.map((t) => t.name),
    joints: joints.map((j) => j.name),
    bones: mesh.skeleton.bones.length,
    times,
    skin_error: skinError,
    frames,
  }));
}
