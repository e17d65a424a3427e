/* FastSLAM course slides: navigation, scaling, notes, print view, and self-checks.
   No libraries, no network. Keys: see the help (? or H).
   After loading, <body> carries data-ready="1" plus what the checks found:
   data-slides (count), data-images ("ok" or "broken:<src>,..."), data-overflow
   (slide numbers whose content does not fit, empty if none), data-small-figures. */
(function () {
  "use strict";
  var W = 1280, H = 720, NOTES_H = 280;
  var slides = Array.prototype.slice.call(document.querySelectorAll("section.slide"));
  var deck = document.getElementById("deck");
  var help = document.getElementById("help");
  var body = document.body;
  var current = 0;
  var typed = "";

  function fromHash() {
    var n = parseInt((location.hash || "").replace(/^#/, ""), 10);
    return isNaN(n) ? 0 : Math.min(Math.max(n - 1, 0), slides.length - 1);
  }

  function show(i) {
    if (!slides.length) return;
    current = Math.min(Math.max(i, 0), slides.length - 1);
    slides.forEach(function (s, k) { s.classList.toggle("current", k === current); });
    var h = "#" + (current + 1);
    if (location.hash !== h) {
      try { history.replaceState(null, "", h); } catch (e) { location.hash = h; }
    }
    body.dataset.current = String(current + 1);
  }

  function fit() {
    if (body.classList.contains("print-view")) {
      deck.style.transform = "none";
      body.style.zoom = String(Math.min(1, (window.innerWidth - 40) / W));
      return;
    }
    body.style.zoom = "";
    var h = H + (body.classList.contains("show-notes") ? NOTES_H : 0);
    var s = Math.min(window.innerWidth / W, window.innerHeight / h);
    var dx = (window.innerWidth - W * s) / 2, dy = (window.innerHeight - h * s) / 2;
    deck.style.transform = "translate(" + dx + "px," + dy + "px) scale(" + s + ")";
  }

  function togglePrint(on) {
    body.classList.toggle("print-view", on);
    fit();
    if (on) slides[current].scrollIntoView();
    else show(current);
  }

  function toggleFullscreen() {
    if (!document.fullscreenElement) {
      if (document.documentElement.requestFullscreen) document.documentElement.requestFullscreen();
    } else if (document.exitFullscreen) {
      document.exitFullscreen();
    }
  }

  document.addEventListener("keydown", function (e) {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    var k = e.key;
    if (/^[0-9]$/.test(k)) { typed += k; return; }
    if (k === "Enter" && typed) { show(parseInt(typed, 10) - 1); typed = ""; e.preventDefault(); return; }
    typed = "";
    if (body.classList.contains("print-view") && k !== "p" && k !== "P" && k !== "Escape") return;
    switch (k) {
      case "ArrowRight": case "ArrowDown": case "PageDown": case "Enter":
        show(current + 1); break;
      case " ": case "Spacebar":
        show(current + (e.shiftKey ? -1 : 1)); break;
      case "ArrowLeft": case "ArrowUp": case "PageUp": case "Backspace":
        show(current - 1); break;
      case "Home": show(0); break;
      case "End": show(slides.length - 1); break;
      case "n": case "N": body.classList.toggle("show-notes"); fit(); break;
      case "p": case "P": togglePrint(!body.classList.contains("print-view")); break;
      case "Escape": if (body.classList.contains("print-view")) togglePrint(false); if (help) help.hidden = true; break;
      case "f": case "F": toggleFullscreen(); break;
      case "?": case "h": case "H": if (help) help.hidden = !help.hidden; break;
      default: return;
    }
    e.preventDefault();
  });

  document.getElementById("stage").addEventListener("click", function (e) {
    if (body.classList.contains("print-view") || (window.getSelection && String(window.getSelection()))) return;
    if (e.target.closest && e.target.closest("a, pre, .notes")) return;
    show(current + (e.clientX < window.innerWidth / 3 ? -1 : 1));
  });

  window.addEventListener("resize", fit);
  window.addEventListener("hashchange", function () { show(fromHash()); });
  window.addEventListener("beforeprint", function () { body.dataset.wasPrint = body.classList.contains("print-view") ? "1" : ""; });

  /* Self-checks, for the build's browser test and for authors: which images failed
     to load, and which slides overflow their 1280 x 720 frame. */
  function checks() {
    var broken = [], small = [], over = [];
    Array.prototype.forEach.call(document.images, function (img) {
      if (!img.complete || !img.naturalWidth) broken.push(img.getAttribute("src"));
    });
    slides.forEach(function (s, k) {
      var els = s.querySelectorAll(".frame, .content, .col, .box, pre.code, table, .eq");
      for (var i = 0; i < els.length; i++) {
        var el = els[i];
        if (el.scrollHeight > el.clientHeight + 2 || el.scrollWidth > el.clientWidth + 2) { over.push(k + 1); break; }
      }
      var r = s.getBoundingClientRect(), sc = r.width / W;
      var kids = s.querySelectorAll(".content *");
      for (var j = 0; j < kids.length; j++) {
        var q = kids[j].getBoundingClientRect();
        if (q.width && (q.right > r.right + 1 || q.bottom > r.bottom - 46 * sc)) { if (over.indexOf(k + 1) < 0) over.push(k + 1); break; }
      }
      /* A display equation wider than its column is shrunk by max-width: more than 20 % is too small to read. */
      s.querySelectorAll("svg.math.display").forEach(function (svg) {
        var want = parseFloat(svg.style.width) * parseFloat(getComputedStyle(svg).fontSize) * sc;
        if (want && svg.getBoundingClientRect().width < 0.8 * want && over.indexOf(k + 1) < 0) over.push(k + 1);
      });
      s.querySelectorAll("figure.fig img").forEach(function (img) {
        if (img.clientHeight < 150) small.push((k + 1) + ":" + img.getAttribute("src"));
      });
    });
    body.dataset.slides = String(slides.length);
    body.dataset.images = broken.length ? "broken:" + broken.join(",") : "ok";
    body.dataset.overflow = over.join(",");
    body.dataset.smallFigures = small.join(",");
    body.dataset.math = String(document.querySelectorAll("svg.math").length);
    body.dataset.ready = "1";
  }

  if (/[?&]print\b/.test(location.search)) body.classList.add("print-view");
  if (/[?&]notes\b/.test(location.search)) body.classList.add("show-notes");
  show(fromHash());
  fit();
  window.addEventListener("load", function () {
    var fonts = document.fonts && document.fonts.ready ? document.fonts.ready : Promise.resolve();
    fonts.then(function () {
      /* Layout checks need every slide laid out: they are all (hidden ones use visibility). */
      checks();
    });
  });
})();
