// Loads a .glb with three.js's GLTFLoader and prints, for every keyframe time of its first
// animation (played by three's AnimationMixer), the skinned and morphed vertex positions and
// the world positions of the named nodes, all in world space, as one JSON line per frame.
//
// Positions are computed with three's own objects: the mesh's morph targets (relative, as
// GLTFLoader loads them) weighted by its morphTargetInfluences, then the skeleton's bone
// matrices (bone.matrixWorld x boneInverse, Skeleton.update) as SkinnedMesh.applyBoneTransform
// applies them, over every joint set: three keeps JOINTS_0/WEIGHTS_0 as skinIndex/skinWeight and
// loads JOINTS_n/WEIGHTS_n (n > 0) as the attributes joints_n/weights_n, which its renderer does
// not use, so they are summed here the same way.
import { readFileSync } from 'node:fs';
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

const file = process.argv[2];
const bytes = readFileSync(file);
const buffer = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(buffer, '', resolve, reject));

let mesh = null;
gltf.scene.traverse((o) => { if (o.isSkinnedMesh) mesh = o; });
if (!mesh) throw new Error(`${file}: no skinned mesh`);
const geometry = mesh.geometry;
const base = geometry.attributes.position;
const morphs = geometry.morphAttributes.position || [];
if (!geometry.morphTargetsRelative) throw new Error('expected relative morph targets');
// GLTFLoader rescales the first set's four weights to sum to 1 (SkinnedMesh.normalizeSkinWeights,
// since its renderer uses four influences only), which is wrong for a file whose vertices have
// more: the first set's weights are read again, as stored, through three's own parser.
const parser = gltf.parser;
const primitiveDef = parser.json.meshes[parser.associations.get(mesh).meshes].primitives[parser.associations.get(mesh).primitives];
const weightsDef = parser.json.accessors[primitiveDef.attributes.WEIGHTS_0];
if (weightsDef.componentType !== 5126 || weightsDef.byteOffset) throw new Error('expected plain float WEIGHTS_0');
const rawView = await parser.loadBufferView(weightsDef.bufferView);
const weights0 = new THREE.BufferAttribute(new Float32Array(rawView, 0, weightsDef.count * 4), 4);
const sets = [[geometry.attributes.skinIndex, weights0]];
for (let n = 1; geometry.attributes[`joints_${n}`]; n++) {
  sets.push([geometry.attributes[`joints_${n}`], geometry.attributes[`weights_${n}`]]);
}

const clip = gltf.animations[0];
const times = [...new Set(clip.tracks.flatMap((t) => Array.from(t.times)))].sort((a, b) => a - b);
const mixer = new THREE.AnimationMixer(gltf.scene);
const action = mixer.clipAction(clip);
action.setLoop(THREE.LoopOnce, 1);
action.clampWhenFinished = true;
action.play();

const v = new THREE.Vector3();
const skinned = new THREE.Vector3();
const tmp = new THREE.Vector3();
for (const time of times) {
  mixer.setTime(time);
  gltf.scene.updateMatrixWorld(true);
  mesh.skeleton.update();
  const bones = mesh.skeleton.boneMatrices;
  const boneMatrix = new THREE.Matrix4();
  const influences = mesh.morphTargetInfluences;
  const vertices = [];
  for (let i = 0; i < base.count; i++) {
    v.fromBufferAttribute(base, i);
    for (let k = 0; k < morphs.length; k++) {
      if (influences[k] !== 0) v.addScaledVector(tmp.fromBufferAttribute(morphs[k], i), influences[k]);
    }
    v.applyMatrix4(mesh.bindMatrix);
    skinned.set(0, 0, 0);
    for (const [joints, weights] of sets) {
      for (let c = 0; c < 4; c++) {
        const w = weights.getComponent(i, c);
        if (w === 0) continue;
        boneMatrix.fromArray(bones, joints.getComponent(i, c) * 16);
        skinned.addScaledVector(tmp.copy(v).applyMatrix4(boneMatrix), w);
      }
    }
    skinned.applyMatrix4(mesh.bindMatrixInverse).applyMatrix4(mesh.matrixWorld);
    vertices.push(skinned.x, skinned.y, skinned.z);
  }
  const nodes = {};
  gltf.scene.traverse((o) => {
    if (o.name) { const p = o.getWorldPosition(new THREE.Vector3()); nodes[o.name] = [p.x, p.y, p.z]; }
  });
  console.log(JSON.stringify({ time, joint_sets: sets.length, morph_targets: morphs.length, vertices, nodes }));
}
