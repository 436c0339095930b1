// The parts of three.js that view.js uses: vendor.sh bundles them into three-view.min.js (the global THREE), and
// esbuild leaves out the rest of three.
export {
  AxesHelper, Box3, BufferGeometry, Color, ConeGeometry, Float32BufferAttribute, GridHelper, InstancedMesh,
  LineBasicMaterial, LineSegments, Matrix4, Mesh, MeshBasicMaterial, OctahedronGeometry, PerspectiveCamera, Points,
  PointsMaterial, Quaternion, Raycaster, Scene, Sphere, Vector2, Vector3, WebGLRenderer,
} from "three";
export { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
