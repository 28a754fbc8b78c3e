// stibvs report: sortable and filterable tables, lazily loaded plotly.js figures.
// Vanilla JS, no network: plotly.min.js and every figure are files of the report folder,
// loaded with <script> tags (which also work from a copied folder opened as file://).
(function () {
  "use strict";
  var assets = document.body.getAttribute("data-assets") || "assets/";
  var plotlyReady = null;

  function loadScript(src) {
    return new Promise(function (resolve, reject) {
      var s = document.createElement("script");
      s.src = src;
      s.onload = resolve;
      s.onerror = function () { reject(new Error("cannot load " + src)); };
      document.head.appendChild(s);
    });
  }

  function plotly() {
    if (!plotlyReady) {
      plotlyReady = window.Plotly ? Promise.resolve() : loadScript(assets + "plotly.min.js");
    }
    return plotlyReady;
  }

  // Called by every figure file: stibvsFigure(id, {data, layout}).
  window.stibvsFigure = function (id, spec) {
    var el = document.querySelector('figure[data-fig="' + id + '"]');
    if (!el) { return; }
    var div = el.querySelector(".plot");
    window.Plotly.newPlot(div, spec.data, spec.layout,
                          {responsive: true, displaylogo: false}).then(function () {
      el.setAttribute("data-state", "done");
    });
  };

  function loadFigure(el) {
    if (el.getAttribute("data-state")) { return; }
    el.setAttribute("data-state", "loading");
    plotly().then(function () { return loadScript(el.getAttribute("data-src")); })
      .catch(function (err) {
        el.setAttribute("data-state", "error");
        console.error(err.message);
      });
  }

  var figs = document.querySelectorAll("figure.fig[data-src]");
  if ("IntersectionObserver" in window) {
    var io = new IntersectionObserver(function (entries) {
      entries.forEach(function (e) {
        if (e.isIntersecting) { io.unobserve(e.target); loadFigure(e.target); }
      });
    }, {rootMargin: "400px"});
    figs.forEach(function (el) { io.observe(el); });
  } else {
    figs.forEach(loadFigure);
  }

  // --- sorting: click a header; numbers sort as numbers (cell data-v), text as text ---
  function cellKey(row, col) {
    var c = row.cells[col];
    var v = c.hasAttribute("data-v") ? c.getAttribute("data-v") : c.textContent.trim();
    var n = Number(v);
    return (v !== "" && isFinite(n)) ? n : v.toLowerCase();
  }

  function sortBy(table, th) {
    var col = Array.prototype.indexOf.call(th.parentNode.children, th);
    var asc = th.getAttribute("aria-sort") !== "ascending";
    table.querySelectorAll("th").forEach(function (h) { h.removeAttribute("aria-sort"); });
    th.setAttribute("aria-sort", asc ? "ascending" : "descending");
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    rows.sort(function (a, b) {
      var x = cellKey(a, col), y = cellKey(b, col), r;
      if (typeof x === "number" && typeof y === "number") { r = x - y; }
      else if (typeof x === "number") { r = -1; }
      else if (typeof y === "number") { r = 1; }
      else { r = x < y ? -1 : (x > y ? 1 : 0); }
      return asc ? r : -r;
    });
    rows.forEach(function (r) { body.appendChild(r); });
  }

  document.querySelectorAll("table.sortable").forEach(function (table) {
    table.querySelectorAll("thead th").forEach(function (th) {
      th.title = "click to sort";
      th.addEventListener("click", function () { sortBy(table, th); });
    });
  });

  // --- filtering: every word typed must appear in the row ------------------------------
  document.querySelectorAll("input[data-filter]").forEach(function (input) {
    var table = document.getElementById(input.getAttribute("data-filter"));
    var count = document.getElementById(input.getAttribute("data-filter") + "-count");
    function apply() {
      var words = input.value.toLowerCase().split(/\s+/).filter(Boolean);
      var shown = 0, rows = table.tBodies[0].rows;
      for (var i = 0; i < rows.length; i++) {
        var text = rows[i].textContent.toLowerCase();
        var ok = words.every(function (w) { return text.indexOf(w) >= 0; });
        rows[i].hidden = !ok;
        if (ok) { shown++; }
      }
      if (count) { count.textContent = shown + " of " + rows.length + " shown"; }
    }
    input.addEventListener("input", apply);
    apply();
  });
})();
