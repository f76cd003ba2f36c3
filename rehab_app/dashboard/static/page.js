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
// - The tab's title stays "rehab_app".
// - The window's width (CSS pixels) goes to the dashboard through a hidden input, which
//   places the plots by it (rehab_app/dashboard/layout.py).
(() => {
  "use strict";
  const ESTOP = "Emergency stop";
  const ERROR = ".rehab-field-error";
  const WINDOW_WIDTH = "Window width (px)";
  const setValue = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;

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

  function hideUploadNotices() {
    for (const note of document.querySelectorAll(".mantine-Notification-root")) {
      const text = note.textContent || "";
      if (/^Upload|uploaded successfully|Uploading /.test(text)) {
        note.style.display = "none";
      }
    }
  }

  function reportWidth() {
    for (const label of document.querySelectorAll("label[for]")) {
      if (label.textContent.trim() !== WINDOW_WIDTH) continue;
      const row = label.closest(".mantine-Flex-root");
      const input = row && row.querySelector("input");
      if (!input) continue;
      wrapperOf(row).style.display = "none";
      const width = String(window.innerWidth);
      if (input.value !== width) { // typed as a user would: React sees the change
        setValue.call(input, width);
        input.dispatchEvent(new Event("input", { bubbles: true }));
      }
    }
  }

  function tidy() {
    const button = emergencyStop();
    if (button) button.classList.add("rehab-estop");
    labelInputs();
    markInputs();
    hideUploadNotices();
    reportWidth();
    if (document.title !== "rehab_app") document.title = "rehab_app";
  }

  setInterval(tidy, 150);
  document.addEventListener("DOMContentLoaded", tidy);
})();
