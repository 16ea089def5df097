(function () {
  var DATA = JSON.parse(document.getElementById("viewer-data").textContent);
  var frames = 0;
  function decode(b64, Type) {
    var s = atob(b64), n = s.length, u = new Uint8Array(n);
    for (var i = 0; i < n; i++) u[i] = s.charCodeAt(i);
    return new Type(u.buffer);
  }
  function view(gi, g) {
    var box = document.getElementById("viewer-" + gi);
    var w = box.clientWidth || 800, h = 520;
    var renderer = new THREE.WebGLRenderer({antialias: true, preserveDrawingBuffer: true});
    renderer.setSize(w, h);
    renderer.setClearColor(0xffffff, 1);
    box.appendChild(renderer.domElement);
    var scene = new THREE.Scene();
    scene.add(new THREE.AmbientLight(0xffffff, 0.45));
    var sun = new THREE.DirectionalLight(0xffffff, 0.7);
    sun.position.set(1, 1, 2);
    scene.add(sun);
    var size = g.size || 1000;
    var camera = new THREE.PerspectiveCamera(40, w / h, size / 100, size * 20);
    var target = new THREE.Vector3(0, 0, 0), dist = size * 1.6, theta = 0.6, phi = 0.9;
    var toggles = document.getElementById("viewer-toggles-" + gi);
    var boxes = [];
    // "all" and "none": every part's checkbox at once (a grasp may serve 40 parts)
    ["all", "none"].forEach(function (which) {
      var b = document.createElement("button");
      b.type = "button"; b.className = "toggle-" + which; b.textContent = which;
      b.onclick = function () {
        boxes.forEach(function (cb) { cb.checked = which === "all"; cb.onchange(); });
      };
      toggles.appendChild(b);
    });
    // the sag colours: a dark-blue, teal, yellow ramp over 0 .. the grasp's largest vertex sag
    var RAMP = [[0.267, 0.005, 0.329], [0.128, 0.567, 0.551], [0.993, 0.906, 0.144]];
    function ramp(t) {
      var x = Math.min(1, Math.max(0, t)) * (RAMP.length - 1), i = Math.min(RAMP.length - 2, Math.floor(x)), f = x - i;
      return [0, 1, 2].map(function (c) { return RAMP[i][c] + f * (RAMP[i + 1][c] - RAMP[i][c]); });
    }
    var sagMax = 0, coloured = [];
    g.parts.forEach(function (p) {
      if (!p.sag) return;
      p.sagValues = decode(p.sag, Float32Array);
      for (var i = 0; i < p.sagValues.length; i++) sagMax = Math.max(sagMax, p.sagValues[i]);
    });
    g.parts.forEach(function (p) {
      var pos = decode(p.vertices, Float32Array), idx = decode(p.faces, Uint32Array), band = decode(p.band, Uint8Array);
      var geo = new THREE.BufferGeometry();
      // unindexed, so each face carries its own colour (band or not)
      var nf = idx.length / 3, P = new Float32Array(nf * 9), C = new Float32Array(nf * 9);
      var base = new THREE.Color(p.colour), strong = new THREE.Color(p.colour).multiplyScalar(0.55);
      for (var f = 0; f < nf; f++) {
        var c = band[f] ? strong : base;
        for (var k = 0; k < 3; k++) {
          var v = idx[3 * f + k];
          P[9 * f + 3 * k] = pos[3 * v]; P[9 * f + 3 * k + 1] = pos[3 * v + 1]; P[9 * f + 3 * k + 2] = pos[3 * v + 2];
          C[9 * f + 3 * k] = c.r; C[9 * f + 3 * k + 1] = c.g; C[9 * f + 3 * k + 2] = c.b;
        }
      }
      geo.setAttribute("position", new THREE.BufferAttribute(P, 3));
      geo.setAttribute("color", new THREE.BufferAttribute(C, 3));
      if (p.sagValues) {
        var S = new Float32Array(nf * 9);
        for (var f2 = 0; f2 < nf * 3; f2++) {
          var rgb = ramp(sagMax > 0 ? p.sagValues[idx[f2]] / sagMax : 0);
          S[3 * f2] = rgb[0]; S[3 * f2 + 1] = rgb[1]; S[3 * f2 + 2] = rgb[2];
        }
        coloured.push({geo: geo, plain: C.slice(), sag: S});
      }
      geo.computeVertexNormals();
      var mesh = new THREE.Mesh(geo, new THREE.MeshLambertMaterial({vertexColors: true, side: THREE.DoubleSide,
                                                                     transparent: true, opacity: 0.85}));
      scene.add(mesh);
      var group = new THREE.Group();
      p.approach.forEach(function (a, k) {
        if (a[0] === 0 && a[1] === 0 && a[2] === 0) return;
        var c = g.contacts[k];
        group.add(new THREE.ArrowHelper(new THREE.Vector3(a[0], a[1], a[2]), new THREE.Vector3(c[0], c[1], c[2]),
                                        size * 0.06, new THREE.Color(p.colour).getHex()));
      });
      scene.add(group);
      var label = document.createElement("label");
      var cb = document.createElement("input");
      cb.type = "checkbox"; cb.checked = true;
      cb.onchange = function () { mesh.visible = group.visible = cb.checked; draw(); };
      boxes.push(cb);
      label.appendChild(cb);
      label.appendChild(document.createTextNode(" " + p.name + " "));
      label.style.color = p.colour;
      toggles.appendChild(label);
    });
    if (coloured.length) {
      var sagLabel = document.createElement("label"), sagBox = document.createElement("input");
      // on at load with the page's address ending in #sag (report.html#sag)
      sagBox.type = "checkbox"; sagBox.checked = window.location.hash === "#sag"; sagBox.className = "sag-toggle";
      var paint = function () {
        coloured.forEach(function (m) {
          m.geo.getAttribute("color").array.set(sagBox.checked ? m.sag : m.plain);
          m.geo.getAttribute("color").needsUpdate = true;
        });
      };
      sagBox.onchange = function () { paint(); draw(); };
      if (sagBox.checked) paint();
      document.body.dataset.viewerSag = sagBox.checked ? "on" : "off";
      sagLabel.appendChild(sagBox);
      sagLabel.appendChild(document.createTextNode(" colour by sag (largest " + sagMax.toPrecision(3) + " mm) "));
      toggles.appendChild(sagLabel);
    }
    g.contacts.forEach(function (c, k) {
      var col = new THREE.Color(DATA.clamp_colours[k % DATA.clamp_colours.length]);
      var ball = new THREE.Mesh(new THREE.SphereGeometry(size * 0.012, 16, 12), new THREE.MeshLambertMaterial({color: col}));
      ball.position.set(c[0], c[1], c[2]);
      scene.add(ball);
      var a = g.axes[k];
      scene.add(new THREE.ArrowHelper(new THREE.Vector3(a[0], a[1], a[2]), ball.position.clone(), size * 0.08,
                                      col.getHex()));
    });
    function draw() {
      var s = Math.sin(phi);
      camera.position.set(target.x + dist * s * Math.cos(theta), target.y + dist * s * Math.sin(theta),
                          target.z + dist * Math.cos(phi));
      camera.up.set(0, 0, 1);
      camera.lookAt(target);
      renderer.render(scene, camera);
      frames += 1;
    }
    var drag = null;
    renderer.domElement.addEventListener("mousedown", function (e) {
      drag = {x: e.clientX, y: e.clientY, pan: e.button === 2 || e.shiftKey}; e.preventDefault(); });
    renderer.domElement.addEventListener("contextmenu", function (e) { e.preventDefault(); });
    window.addEventListener("mouseup", function () { drag = null; });
    window.addEventListener("mousemove", function (e) {
      if (!drag) return;
      var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag.x = e.clientX; drag.y = e.clientY;
      if (drag.pan) {
        var right = new THREE.Vector3().setFromMatrixColumn(camera.matrix, 0);
        var up = new THREE.Vector3().setFromMatrixColumn(camera.matrix, 1);
        target.addScaledVector(right, -dx * dist / h).addScaledVector(up, dy * dist / h);
      } else {
        theta -= dx * 0.01;
        phi = Math.min(Math.PI - 0.01, Math.max(0.01, phi - dy * 0.01));
      }
      draw();
    });
    renderer.domElement.addEventListener("wheel", function (e) {
      dist *= Math.exp(e.deltaY * 0.001); e.preventDefault(); draw(); }, {passive: false});
    draw();
    return renderer;
  }
  function check(renderers) {
    // a frame counts only when it holds pixels other than the white background
    var drawn = renderers.some(function (r) {
      var gl = r.getContext(), w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
      var px = new Uint8Array(w * h * 4);
      gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
      for (var i = 0; i < px.length; i += 4) {
        if (px[i] < 250 || px[i + 1] < 250 || px[i + 2] < 250) return true;
      }
      return false;
    });
    document.body.dataset.viewerFrames = drawn ? String(frames) : "0";
  }
  try {
    var renderers = DATA.grasps.map(function (g, gi) { return view(gi, g); });
    requestAnimationFrame(function () { check(renderers); });
  } catch (err) {
    document.body.dataset.viewerFrames = "0";
    document.body.dataset.viewerError = String(err);
    throw err;
  }
})();
