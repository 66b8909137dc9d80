// The mavis Gaussian Splatting viewer (bundled into dist/viewer.js by `npm run build`).
//
// The page (written by `mavis view` and the batch report, pipeline/report.cc) sets
// window.MAVIS_VIEW before loading this script:
//   { title, model: "model.js", gaussians, center: [x y z], radius,
//     views: [{name, position: [x y z], rotation: [9, world_from_cam row-major, OpenCV axes],
//              fx, fy, width, height}], start: index of the first view or -1 }
// model.js calls window.mavisModel("<base64 of the .splat bytes>"): a script, not fetch(), so the
// page works from file://. It is loaded when the viewer starts, not with the report page.
// window.mavisViewer.state becomes "ready" once the model is drawn ("error" with a message
// when it fails), for the browser tests (tests/browser/).
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { SparkRenderer, SplatFileType, SplatMesh } from "@sparkjsdev/spark";

const config = window.MAVIS_VIEW;
const status = document.getElementById("status");
const viewer = (window.mavisViewer = { state: "loading", message: "" });

function setStatus(text) {
  status.textContent = text;
}

function fail(error) {
  viewer.state = "error";
  viewer.message = String(error && error.message ? error.message : error);
  setStatus(`viewer: ${viewer.message}`);
  status.classList.add("error");
  console.error(`mavis viewer: ${viewer.message}`);
}

function loadModel(src) {
  return new Promise((resolve, reject) => {
    window.mavisModel = (base64) => {
      const text = atob(base64);
      const bytes = new Uint8Array(text.length);
      for (let i = 0; i < text.length; ++i) bytes[i] = text.charCodeAt(i);
      resolve(bytes);
    };
    const script = document.createElement("script");
    script.src = src;
    script.onerror = () => reject(new Error(`cannot load ${src}`));
    document.head.appendChild(script);
  });
}

// A three.js camera looking along the OpenCV camera's +z with its y down.
function placeCamera(camera, controls, view) {
  const r = view.rotation;
  const right = new THREE.Vector3(r[0], r[3], r[6]);
  const down = new THREE.Vector3(r[1], r[4], r[7]);
  const forward = new THREE.Vector3(r[2], r[5], r[8]);
  camera.position.fromArray(view.position);
  camera.quaternion.setFromRotationMatrix(new THREE.Matrix4().makeBasis(right, down.negate(), forward.clone().negate()));
  camera.fov = THREE.MathUtils.radToDeg(2 * Math.atan(view.height / (2 * view.fy)));
  camera.updateProjectionMatrix();
  // Orbit about the point of the view ray nearest the model's centre.
  const centre = new THREE.Vector3().fromArray(config.center);
  const depth = Math.max(centre.clone().sub(camera.position).dot(forward), 0.1 * config.radius);
  controls.target.copy(camera.position).addScaledVector(forward, depth);
  controls.update();
}

// Frusta of the training views, 1/5 of the model's radius deep.
function frusta(views) {
  const points = [];
  const depth = 0.2 * config.radius;
  for (const v of views) {
    const r = v.rotation;
    const apex = new THREE.Vector3().fromArray(v.position);
    const corner = (sx, sy) => {
      const x = ((sx * v.width) / (2 * v.fx)) * depth;
      const y = ((sy * v.height) / (2 * v.fy)) * depth;
      const world = (row) => r[3 * row] * x + r[3 * row + 1] * y + r[3 * row + 2] * depth;
      return new THREE.Vector3(world(0), world(1), world(2)).add(apex);
    };
    const c = [corner(-1, -1), corner(1, -1), corner(1, 1), corner(-1, 1)];
    for (let i = 0; i < 4; ++i) points.push(apex, c[i], c[i], c[(i + 1) % 4]);
  }
  const geometry = new THREE.BufferGeometry().setFromPoints(points);
  return new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ color: 0xffb000 }));
}

async function main() {
  const canvas = document.getElementById("canvas");
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: false });
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setClearColor(0x202428);
  const scene = new THREE.Scene();
  scene.add(new SparkRenderer({ renderer }));
  const camera = new THREE.PerspectiveCamera(50, 1, 0.01 * config.radius, 100 * config.radius);
  camera.up.set(0, 0, 1);  // mavis worlds are z up
  const controls = new OrbitControls(camera, canvas);
  const cameras = frusta(config.views);
  cameras.visible = false;
  scene.add(cameras);

  const resize = () => {
    renderer.setSize(window.innerWidth, window.innerHeight, false);
    camera.aspect = window.innerWidth / Math.max(window.innerHeight, 1);
    camera.updateProjectionMatrix();
  };
  window.addEventListener("resize", resize);
  resize();

  const select = document.getElementById("views");
  config.views.forEach((v, i) => select.add(new Option(v.name, String(i))));
  select.addEventListener("change", () => {
    if (select.value !== "") placeCamera(camera, controls, config.views[Number(select.value)]);
  });
  document.getElementById("frusta").addEventListener("change", (e) => {
    cameras.visible = e.target.checked;
  });
  if (config.start >= 0) {
    select.value = String(config.start);
    placeCamera(camera, controls, config.views[config.start]);
  } else {
    select.hidden = true;
    camera.position.fromArray(config.center).add(new THREE.Vector3(2.5, -2.5, 1.5).multiplyScalar(config.radius));
    controls.target.fromArray(config.center);
    controls.update();
  }

  setStatus(`loading ${config.gaussians} Gaussians…`);
  const bytes = await loadModel(config.model);
  const mesh = new SplatMesh({ fileBytes: bytes, fileType: SplatFileType.SPLAT });
  scene.add(mesh);
  await mesh.initialized;
  setStatus(`${config.title}: ${config.gaussians} Gaussians · drag to orbit, right-drag to pan, wheel to zoom`);

  let frames = 0;
  renderer.setAnimationLoop(() => {
    controls.update();
    renderer.render(scene, camera);
    // Spark sorts in a worker: give it a few frames before saying the model is drawn.
    if (++frames === 8) viewer.state = "ready";
  });
}

window.addEventListener("error", (e) => fail(e.error || e.message));
window.addEventListener("unhandledrejection", (e) => fail(e.reason));
main().catch(fail);
