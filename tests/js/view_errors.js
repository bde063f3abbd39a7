// Injected first into the page under test (tests/view_html.rs): every error, rejected promise,
// console.error and Content-Security-Policy violation is kept for the scenario to report.
window.__mlErrors = [];
window.addEventListener('error', (e) => window.__mlErrors.push('error: ' + e.message));
window.addEventListener('unhandledrejection', (e) => window.__mlErrors.push('rejection: ' + String(e.reason)));
document.addEventListener('securitypolicyviolation', (e) => window.__mlErrors.push('csp: ' + e.violatedDirective + ' ' + e.blockedURI));
(() => { const original = console.error; console.error = (...a) => { window.__mlErrors.push('console: ' + a.join(' ')); original.apply(console, a); }; })();
