"""The report's stylesheet (one ``<style>`` element of every page, :func:`redham.reports.page.page`)."""

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;margin:0;color:#1b1b1b;background:#f6f7f9}
main{max-width:1560px;margin:0 auto;padding:16px 18px 60px}
h1{font-size:24px;margin:6px 0 2px} h2{font-size:19px;margin:30px 0 10px;border-bottom:1px solid #d9dce1;padding-bottom:4px}
h3{font-size:14px;margin:16px 0 6px;color:#333}
nav{font-size:13px;margin:6px 0 14px} nav a{margin-right:12px;color:#1f5fa8;text-decoration:none}
.sub{color:#555;margin:0 0 8px;font-size:14px}
table{border-collapse:collapse;font-size:12px;background:#fff}
th,td{border:1px solid #dde0e5;padding:4px 7px;vertical-align:top;text-align:left}
thead th{background:#eef1f5;font-weight:600;vertical-align:bottom} thead th.group{text-align:center;vertical-align:middle}
table.runs th, table.runs td{padding:4px 5px}
td.num{font-family:ui-monospace,"DejaVu Sans Mono",monospace;text-align:right;white-space:nowrap}
td.runid, span.runid{font-family:ui-monospace,"DejaVu Sans Mono",monospace;white-space:nowrap}
table.runs td.runid{position:sticky;left:0;z-index:1;background:#fff;box-shadow:1px 0 0 #dde0e5}
table.runs thead th.runid{position:sticky;left:0;z-index:2}
sup.noteref{font-family:system-ui,sans-serif;margin-left:2px} sup.noteref a{color:#1f5fa8;text-decoration:none}
ol.runnotes{font-size:12px;color:#333;margin:6px 0 2px;padding-left:24px;max-width:1200px} ol.runnotes li{margin:2px 0}
.small{font-size:11px;color:#444;max-width:130px;margin-top:2px} .small.budget{max-width:none;white-space:nowrap} td.nowrap{white-space:nowrap}
.unit{font-weight:400;color:#666;font-size:11px}
.tablewrap{overflow-x:auto}
table.kv th{background:#eef1f5;width:220px} table.kv td{font-family:ui-monospace,"DejaVu Sans Mono",monospace}
table.state{margin:2px 0} table.state th, table.state td{padding:2px 6px;font-size:11px;width:auto;background:#fff;font-weight:400}
tr.reason td{background:#fff8e6;color:#5a4300;font-size:13px;border-top:none}
.reasontext{position:sticky;left:8px;max-width:calc(100vw - 90px)}
tr.reason.status-failed td{background:#fdecec;color:#7a1010}
tr.run.status-unsupported td, tr.run.status-failed td{border-bottom:none}
.badge{display:inline-block;padding:1px 8px;border-radius:9px;font-size:12px;font-weight:600;white-space:nowrap}
.badge.good{background:#dff3e3;color:#17612a} .badge.bad{background:#fbdada;color:#8a1111}
.badge.neutral{background:#eceef1;color:#444}
.swatch{display:inline-block;width:11px;height:11px;border-radius:2px;margin-right:6px;vertical-align:-1px}
.verdict{font-weight:600;padding:6px 10px;border-radius:4px;display:inline-block;margin:4px 0 10px}
.verdict.good{background:#dff3e3;color:#17612a} .verdict.bad{background:#fbdada;color:#8a1111}
.figure{background:#fff;border:1px solid #dde0e5;border-radius:4px;margin:14px 0;padding:6px 8px}
.caption{font-size:12px;color:#555;margin:4px 2px 2px}
.missing{color:#6b6b6b;font-style:italic}
pre.cmd{background:#1f2430;color:#e6e6e6;padding:10px 12px;border-radius:4px;overflow-x:auto;font-size:13px}
table.matrix td{font-size:12px;max-width:260px}
td.js-native{background:#dff3e3} td.js-composed{background:#fff3d6} td.js-unsupported{background:#fbdada}
td.js-short{white-space:nowrap;cursor:help;text-align:center}
td.js-missing{color:#888;font-style:italic}
p.zoh{background:#eef4fb;border:1px solid #c9d9ee;padding:6px 10px;font-size:13px;max-width:1100px}
.notes{background:#fff8e6;border:1px solid #f0d9a0;padding:6px 10px;font-size:13px}
"""
