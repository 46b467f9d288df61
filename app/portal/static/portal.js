// co2ta portal: drag-and-drop onto the upload form and live job status. The pages work without it.
"use strict";

const POLL_INTERVAL_MS = 2000;

function enableDropZone(zone) {
  const input = zone.querySelector("input[type=file]");
  const name = zone.querySelector("[data-drop-name]");
  const showName = () => { if (input.files.length) name.textContent = "Chosen: " + input.files[0].name; };
  input.addEventListener("change", showName);
  ["dragenter", "dragover"].forEach((type) => zone.addEventListener(type, (event) => {
    event.preventDefault();
    zone.classList.add("dragging");
  }));
  ["dragleave", "drop"].forEach((type) => zone.addEventListener(type, () => zone.classList.remove("dragging")));
  zone.addEventListener("drop", (event) => {
    event.preventDefault();
    if (event.dataTransfer.files.length) {
      input.files = event.dataTransfer.files;
      showName();
    }
  });
}

function updateJob(element, job) {
  const status = element.querySelector("[data-field=status]");
  if (status) status.innerHTML = `<span class="status status-${job.status}">${job.status}</span>`;
  const progress = element.querySelector("[data-field=progress]");
  if (progress) { progress.value = job.progress_pct; progress.textContent = job.progress_pct + " %"; }
  const progressText = element.querySelector("[data-field=progress-text]");
  if (progressText) progressText.textContent = job.progress_pct + " %";
  const stage = element.querySelector("[data-field=stage]");
  if (stage) stage.textContent = job.stage;
  const attempts = element.querySelector("[data-field=attempts]");
  if (attempts) attempts.textContent = attempts.textContent.replace(/^\d+/, job.attempts);
  const error = element.querySelector("[data-field=error]");
  if (error) { error.textContent = job.error || ""; error.hidden = !job.error; }
  const verdict = element.querySelector("[data-field=verdict]");
  if (verdict && job.verdict) {
    verdict.innerHTML = "";
    const link = document.createElement("a");
    link.href = job.result_url;
    link.textContent = job.verdict_label;
    verdict.appendChild(link);
  }
  const resultLink = element.querySelector("[data-field=result-link]");
  if (resultLink) resultLink.hidden = job.status !== "succeeded";
  const live = element.querySelector("[data-field=live]");
  if (live && !job.active) live.textContent = "The job has ended: " + job.status + ".";
}

function pollStatus(container) {
  const url = container.dataset.statusUrl;
  const tick = async () => {
    let answer;
    try {
      answer = await fetch(url, { credentials: "same-origin", headers: { Accept: "application/json" } });
    } catch (problem) {
      setTimeout(tick, POLL_INTERVAL_MS * 2);  // the service may be restarting: try again later
      return;
    }
    if (!answer.ok) return;  // signed out: the next page load shows the sign-in page
    const jobs = new Map((await answer.json()).jobs.map((job) => [job.job_id, job]));
    let anyActive = false;
    const elements = container.matches("[data-job-id]") ? [container] : container.querySelectorAll("[data-job-id]");
    elements.forEach((element) => {
      const job = jobs.get(element.dataset.jobId);
      if (!job) return;
      updateJob(element, job);
      anyActive = anyActive || job.active;
    });
    if (anyActive) setTimeout(tick, POLL_INTERVAL_MS);
  };
  setTimeout(tick, POLL_INTERVAL_MS);
}

document.addEventListener("DOMContentLoaded", () => {
  document.querySelectorAll("[data-drop-zone]").forEach(enableDropZone);
  document.querySelectorAll("[data-status-url]").forEach(pollStatus);
});
