// rehab_app's additions to viser's page (served by rehab_app/dashboard/page.py).
//
// - Escape presses the emergency stop, wherever the focus is (a text box included).
// - The emergency stop button is made large (it is found by its label).
// - An input followed by a refused-value message is marked invalid: red border and
//   aria-invalid, so that it is seen and announced where it is.
// - Every input is named by its label (viser's text inputs are not, for assistive
//   technology: their label points at another element).
// - viser's own upload notifications are hidden: they announce "uploaded successfully"
//   even when the dashboard refuses the file (the dashboard says what it did).
// - A dialog's last two buttons (its answer) stay in view while a long form scrolls.
// - A dashed line's legend marker is dashed (uPlot draws every marker solid).
// - The tab's title stays "rehab_app".
// - The window's width (CSS pixels) goes to the dashboard through a hidden input, which
//   places the plots by it (rehab_app/dashboard/layout.py).
// - A heartbeat every HEARTBEAT_MS, a new value of another hidden input, tells the
//   dashboard this screen is alive (rehab_app/dashboard/heartbeat.py): timed by a worker
//   of its own (a hidden tab's timers are slowed, a worker's are not), sent from this
//   thread (a stuck page sends none), and handed straight to the worker that holds
//   viser's websocket (viser's input throttle keeps only the newest message it holds
//   back: a heartbeat there could replace a keystroke or a click).
(() => {
  "use strict";
  const ESTOP = "Emergency stop";
  const ERROR = ".rehab-field-error";
  const WINDOW_WIDTH = "Window width (px)";
  const HEARTBEAT = "Screen heartbeat";
  const HEARTBEAT_MS = 500;
  const setValue = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;

  // viser's websocket lives in a worker it makes when the page starts (after this
  // script): each worker is watched, and the one that says "connected" is the socket's.
  const NativeWorker = window.Worker;
  let socket = null;
  window.Worker = class extends NativeWorker {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (event) => {
        const kind = event.data && event.data.type;
        if (kind === "connected") socket = this;
        else if (kind === "closed" && socket === this) socket = null;
      });
    }
  };

  function emergencyStop() {
    return Array.from(document.querySelectorAll("button")).find(
      (b) => b.textContent.trim().startsWith(ESTOP));
  }

  window.addEventListener("keydown", (event) => {
    if (event.key !== "Escape" || event.repeat) return;
    const button = emergencyStop();
    if (button) button.click();
  }, true);

  // The wrapper of a GUI element is the ancestor that is a child of the element list.
  function wrapperOf(node) {
    let n = node;
    while (n && n.parentElement && !n.previousElementSibling && !n.nextElementSibling) {
      n = n.parentElement;
    }
    return n;
  }

  function markInputs() {
    const invalid = new Set();
    for (const message of document.querySelectorAll(ERROR)) {
      if (!message.offsetParent) continue; // hidden
      const before = wrapperOf(message).previousElementSibling;
      const input = before && before.querySelector("input, textarea");
      if (input) invalid.add(input);
    }
    for (const input of document.querySelectorAll("input[aria-invalid]")) {
      if (!invalid.has(input)) {
        input.removeAttribute("aria-invalid");
        input.classList.remove("rehab-invalid");
      }
    }
    for (const input of invalid) {
      input.setAttribute("aria-invalid", "true");
      input.classList.add("rehab-invalid");
    }
  }

  function labelInputs() {
    for (const label of document.querySelectorAll("label[for]")) {
      const row = label.closest(".mantine-Flex-root");
      const input = row && row.querySelector("input, textarea");
      if (input && !input.getAttribute("aria-label") && !input.labels?.length) {
        input.setAttribute("aria-label", label.textContent.trim());
      }
    }
  }

  // uPlot draws every legend marker solid: a dashed line's ("… target") is dashed here.
  function dashTargetMarkers() {
    for (const row of document.querySelectorAll(".u-legend .u-series")) {
      const label = row.querySelector(".u-label");
      const marker = row.querySelector(".u-marker");
      if (label && marker && / target$/.test(label.textContent.trim())) {
        marker.style.borderStyle = "dashed";
        marker.style.borderWidth = "2px";
        marker.style.background = "transparent";
      }
    }
  }

  // A dialog's answer (its last two buttons: Create and Cancel, Hand over and Keep…)
  // stays at the bottom of the dialog while a long form scrolls above it.
  function pinDialogButtons() {
    for (const dialog of document.querySelectorAll(".mantine-Modal-content")) {
      const rows = Array.from(dialog.querySelectorAll("button")).slice(-2).map(wrapperOf);
      let bottom = 0;
      for (const row of rows.reverse()) {
        Object.assign(row.style, { position: "sticky", bottom: `${bottom}px`, zIndex: 2,
          background: "var(--mantine-color-body)" });
        bottom += row.getBoundingClientRect().height;
      }
    }
  }

  function hideUploadNotices() {
    for (const note of document.querySelectorAll(".mantine-Notification-root")) {
      const text = note.textContent || "";
      if (/^Upload|uploaded successfully|Uploading /.test(text)) {
        note.style.display = "none";
      }
    }
  }

  // The hidden inputs labelled `text` (one per screen), each hidden.
  function hiddenInputs(text) {
    const found = [];
    for (const label of document.querySelectorAll("label[for]")) {
      if (label.textContent.trim() !== text) continue;
      const row = label.closest(".mantine-Flex-root");
      const input = row && row.querySelector("input");
      if (!input) continue;
      wrapperOf(row).style.display = "none";
      found.push({ input, uuid: label.htmlFor });
    }
    return found;
  }

  function reportWidth() {
    for (const { input } of hiddenInputs(WINDOW_WIDTH)) {
      const width = String(window.innerWidth);
      if (input.value !== width) { // typed as a user would: React sees the change
        setValue.call(input, width);
        input.dispatchEvent(new Event("input", { bubbles: true }));
      }
    }
  }

  let beats = 0;
  function heartbeat() {
    if (socket === null) return;
    for (const { uuid } of hiddenInputs(HEARTBEAT)) {
      beats += 1; // a new value each time: the dashboard hears only changes
      socket.postMessage({ type: "send", message: {
        type: "GuiUpdateMessage", uuid, updates: { value: String(beats) } } });
    }
  }

  const ticker = new NativeWorker(URL.createObjectURL(new Blob(
    [`setInterval(() => postMessage(0), ${HEARTBEAT_MS});`], { type: "text/javascript" })));
  ticker.onmessage = heartbeat;

  function tidy() {
    const button = emergencyStop();
    if (button) button.classList.add("rehab-estop");
    labelInputs();
    markInputs();
    hideUploadNotices();
    pinDialogButtons();
    dashTargetMarkers();
    reportWidth();
    if (document.title !== "rehab_app") document.title = "rehab_app";
  }

  setInterval(tidy, 150);
  document.addEventListener("DOMContentLoaded", tidy);
})();
